//! First-person views of a racing track, and the paper's teaser of visual
//! disturbances.
//!
//! `cargo run --release --example render_track [-- --track circle] [--out results]`
//!
//! Flies a virtual camera along the track's gate-to-gate path (looking at
//! the next gate, pitched forward as a racing drone would be) and writes
//! `results/render_track-<track>.png`: a grid of 24 views (64×64, shown 3×).
//! Then writes `results/render_disturbances-<track>.png`: one view clean
//! and under the paper's test-time disturbances (hue +0.5, brightness 0.5,
//! 60 blue boxes, 60 random objects), and
//! `results/render_augmentations-<track>.png`: eight views clean (top
//! row), through the paper's training augmentations (random convolution
//! and cutout-color, second row), with patches of the other views pasted
//! in (`policy_tcn::PatchMix`, third row), and both (bottom row), as a
//! DAgger rollout step shows them to the student. `--track` takes a built-in name
//! (`circle`, `figure8`, `splits`) or a track TOML file. Takes about a
//! second after the build.

use anyhow::Result;
use clap::Parser;
use gate_render::{
    DistractorConfig, ImageBatch, Pose, RenderSettings, Renderer, RendererConfig, Scene,
};
use glam::{Quat, Vec3};

/// Render a track's camera views.
#[derive(Parser)]
struct Cli {
    /// Track: circle, figure8, splits, or a track TOML file.
    #[arg(long, default_value = "circle")]
    track: String,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out: std::path::PathBuf,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let out = cli.out;
    let track_def = race_env::Track::load(&cli.track)?;
    let track = track_def.name.as_str();
    let scene: Scene = track_def.scene();
    let mut renderer = Renderer::new(RendererConfig::default())?;
    let info = renderer.adapter_info();
    println!(
        "adapter: {} ({:?}, {:?})",
        info.name, info.backend, info.device_type
    );
    renderer.set_scene(&scene)?;

    // A path through the gate centres; the camera looks at the next gate
    // with a forward pitch of 25° (a drone accelerating toward it).
    let n_views = 24;
    let gates: Vec<Vec3> = scene.gates.iter().map(|g| g.position()).collect();
    let mut poses = Vec::with_capacity(n_views);
    for k in 0..n_views {
        let s = k as f32 / n_views as f32 * gates.len() as f32;
        let i = s.floor() as usize;
        let f = s - i as f32;
        let (a, b) = (gates[i % gates.len()], gates[(i + 1) % gates.len()]);
        let pos = a.lerp(b, f) + Vec3::new(0.0, 0.0, 0.2);
        let dir = (b - pos).normalize();
        let yaw = dir.y.atan2(dir.x);
        poses.push(Pose::new(
            pos,
            Quat::from_rotation_z(yaw) * Quat::from_rotation_y(25f32.to_radians()),
        ));
    }
    let views = renderer.render(&poses, &RenderSettings::default())?;
    std::fs::create_dir_all(&out)?;
    let grid = out.join(format!("render_track-{track}.png"));
    views
        .upscaled(3)
        .save_grid_png(&(0..n_views).collect::<Vec<_>>(), 8, &grid)?;
    println!("wrote {}", grid.display());

    // The teaser: one pose, clean and under each disturbance.
    let pose = [poses[2]];
    let mut panels = Vec::new();
    let clean = renderer.render(&pose, &RenderSettings::default())?;
    panels.push(clean);
    panels.push(renderer.render(
        &pose,
        &RenderSettings {
            hue_shift: 0.5,
            ..Default::default()
        },
    )?);
    panels.push(renderer.render(
        &pose,
        &RenderSettings {
            brightness: 0.5,
            ..Default::default()
        },
    )?);
    for cfg in [
        DistractorConfig {
            blue_boxes: 60,
            random_objects: 0,
            seed: 1,
        },
        DistractorConfig {
            blue_boxes: 0,
            random_objects: 60,
            seed: 1,
        },
    ] {
        renderer.set_scene(&scene.clone().with_distractors(&cfg))?;
        panels.push(renderer.render(&pose, &RenderSettings::default())?);
    }
    let mut data = Vec::new();
    for p in &panels {
        data.extend_from_slice(&p.data);
    }
    let batch = ImageBatch::from_raw(panels.len(), 64, 64, data)?;
    let teaser = out.join(format!("render_disturbances-{track}.png"));
    batch
        .upscaled(4)
        .save_grid_png(&[0, 1, 2, 3, 4], 5, &teaser)?;
    println!(
        "wrote {} (clean | hue +0.5 | brightness 0.5 | 60 blue boxes | 60 random objects)",
        teaser.display()
    );
    for (name, p) in [
        "clean",
        "hue +0.5",
        "brightness 0.5",
        "60 blue boxes",
        "60 random objects",
    ]
    .iter()
    .zip(&panels)
    {
        println!("  {name:<18} mean intensity {:6.1}", p.mean_intensity(0));
    }

    // The training augmentations on eight views, as a rollout step of
    // eight envs (every episode augmented, seeds 1..=8).
    let k = 8;
    let eight = renderer.render(&poses[..k], &RenderSettings::default())?;
    let seeds: Vec<Option<u64>> = (1..=k as u64).map(Some).collect();
    let paper = byol_encoder::AugmentConfig {
        random_conv_prob: 0.8,
        cutout_prob: 0.8,
        max_cutouts: 8,
        max_cutout_px: 16,
        ..Default::default()
    };
    let mix = policy_tcn::PatchMix {
        prob: 1.0,
        ..Default::default()
    };
    let none = byol_encoder::AugmentConfig {
        random_conv_prob: 0.0,
        cutout_prob: 0.0,
        ..paper
    };
    let mut rows = eight.data.clone();
    for (augment, patch_mix) in [
        (paper, policy_tcn::PatchMix::default()),
        (none, mix),
        (paper, mix),
    ] {
        let cfg = policy_tcn::DaggerConfig {
            augment,
            patch_mix,
            cutout_period_steps: 10,
            ..Default::default()
        };
        let mut views = eight.clone();
        cfg.augment_frames(&mut views, &seeds, 0)?;
        rows.extend_from_slice(&views.data);
    }
    let grid = ImageBatch::from_raw(4 * k, 64, 64, rows)?;
    let path = out.join(format!("render_augmentations-{track}.png"));
    grid.upscaled(3)
        .save_grid_png(&(0..4 * k).collect::<Vec<_>>(), k, &path)?;
    println!(
        "wrote {} (rows: clean | random convolution + cutout-color | patch mix | both)",
        path.display()
    );
    Ok(())
}
