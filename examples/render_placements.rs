//! What the camera sees at the start of a track under each distractor
//! placement of a Table II cell, as `reproduce` places them.
//!
//! `cargo run --release --example render_placements [-- --track splits]
//! [--blue-boxes 60 | --random-objects 60] [--placements 8] [--seed 0]`
//!
//! Renders the first view of an episode (the start pose without jitter)
//! clean and with each placement's distractors (seed
//! `race_pipeline::tables::placement_seed(seed, k)`), and measures, per
//! placement, the share of the image the distractors change, and for the
//! first gate its opening's span in pixels and the share of its frame in
//! view and unobstructed. Writes `render_placements-<track>-<cell>.png`
//! (clean first, then placements 0, 1, …) and `.json` into `--out-dir`.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use anyhow::Result;
use clap::Parser;
use gate_render::{DistractorConfig, ImageBatch, RenderSettings, Renderer, RendererConfig};
use race_env::{EnvConfig, RaceVecEnv, Track, VecEnv};
use serde::Serialize;

/// Render the start view under each distractor placement of a cell.
#[derive(Parser)]
struct Cli {
    /// Track name or TOML file.
    #[arg(long, default_value = "splits")]
    track: String,
    /// Blue boxes per placement (the cell `<N> blue boxes`).
    #[arg(long, default_value_t = 60)]
    blue_boxes: usize,
    /// Random objects per placement instead of blue boxes.
    #[arg(long)]
    random_objects: Option<usize>,
    /// Placements (`reproduce --placements`).
    #[arg(long, default_value_t = 8)]
    placements: u64,
    /// Placement offset (`reproduce --seed`; by default the selection draw 0,
    /// not the held-out tables' draw).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out_dir: std::path::PathBuf,
}

/// One placement's view.
#[derive(Serialize)]
struct Row {
    placement: u64,
    distractor_seed: u64,
    /// Share of the pixels that differ from the clean view.
    changed_share: f64,
    /// Share of the first gate's frame in the image and unobstructed.
    first_gate_visible: f32,
}

#[derive(Serialize)]
struct Report {
    track: String,
    cell: String,
    /// Span of the first gate's opening in the clean start view (px, the
    /// longer side of its corners' bounding box).
    first_gate_opening_px: f32,
    image_px: [u32; 2],
    rows: Vec<Row>,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let track = Track::load(&cli.track)?;
    let env_cfg = EnvConfig::for_track(track.clone());
    let camera = env_cfg.camera;
    let mut env_cfg = env_cfg;
    env_cfg.init.jitter_m = 0.0;
    let mut env = RaceVecEnv::new(env_cfg, 1, 0)?;
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(&mut obs)?;
    let pose = env.body_poses();
    let (blue, objects, cell) =
        race_pipeline::cli::distractor_cell(cli.blue_boxes, cli.random_objects);
    let scene = track.scene();
    let mut renderer = Renderer::new(RendererConfig {
        camera,
        ..Default::default()
    })?;
    renderer.set_scene(&scene)?;
    let clean = renderer.render(&pose, &RenderSettings::default())?;
    let truth = scene.ground_truth(&camera, &pose[0]);
    let first = &truth[0];
    let xs = first.corners_px.map(|c| c.x);
    let ys = first.corners_px.map(|c| c.y);
    let span = |v: [f32; 4]| {
        v.iter().cloned().fold(f32::NEG_INFINITY, f32::max)
            - v.iter().cloned().fold(f32::INFINITY, f32::min)
    };
    let opening = span(xs).max(span(ys));
    let mut data = clean.data.clone();
    let mut rows = Vec::new();
    for k in 0..cli.placements {
        let seed = race_pipeline::tables::placement_seed(cli.seed, k);
        let cfg = DistractorConfig {
            blue_boxes: blue,
            random_objects: objects,
            seed,
        };
        cfg.validate()?;
        let placed = scene.clone().with_distractors(&cfg);
        renderer.set_scene(&placed)?;
        let view = renderer.render(&pose, &RenderSettings::default())?;
        let changed = view
            .data
            .chunks_exact(3)
            .zip(clean.data.chunks_exact(3))
            .filter(|(a, b)| a.iter().zip(*b).any(|(x, y)| x.abs_diff(*y) > 8))
            .count();
        let visible = placed.ground_truth(&camera, &pose[0])[0].visible_fraction;
        println!(
            "placement {k} (seed {seed}): {:.0} % of the image changed, first gate {:.0} % visible",
            100.0 * changed as f64 / (clean.width * clean.height) as f64,
            100.0 * visible
        );
        rows.push(Row {
            placement: k,
            distractor_seed: seed,
            changed_share: changed as f64 / (clean.width * clean.height) as f64,
            first_gate_visible: visible,
        });
        data.extend_from_slice(&view.data);
    }
    println!("first gate's opening in the clean start view: {opening:.1} px");
    std::fs::create_dir_all(&cli.out_dir)?;
    let stem = format!(
        "render_placements-{}-{}",
        track.name,
        cell.replace(' ', "-")
    );
    let n = 1 + cli.placements as usize;
    let batch = ImageBatch::from_raw(n, clean.height, clean.width, data)?;
    let png = cli.out_dir.join(format!("{stem}.png"));
    batch
        .upscaled(3)
        .save_grid_png(&(0..n).collect::<Vec<_>>(), n, &png)?;
    let report = Report {
        track: track.name.clone(),
        cell,
        first_gate_opening_px: opening,
        image_px: [camera.width, camera.height],
        rows,
    };
    let json = cli.out_dir.join(format!("{stem}.json"));
    std::fs::write(&json, serde_json::to_string_pretty(&report)?)?;
    println!("wrote {} and {}", png.display(), json.display());
    Ok(())
}
