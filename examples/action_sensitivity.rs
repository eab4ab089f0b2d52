//! Where along a flight a visual disturbance moves the vision student's
//! action.
//!
//! `cargo run --release --example action_sensitivity [-- --track splits] [--weights PATH] [--blue-boxes 60 | --random-objects N] [--hue H] [--brightness B] [--placement K] [--episodes 10] [--seed S]`
//!
//! Flies the student (the shipped one, or `--weights`: a checkpoint or an
//! ensemble file) through the evaluation's clean episodes while a second
//! copy of it sees the same poses under the disturbance
//! (`race_pipeline::sensitivity`): per control step, the distance between
//! the two copies' actions and, for scale, the clean student's distance to
//! its teacher's action at that state. Distractors are placed as the
//! tables' run `K` places them (seed 10000 + seed + K); the episodes use
//! run `K`'s env seeds. Writes
//! `results/action_sensitivity-<track>-<disturbance>.json` (every step of
//! every episode, 0.1 s means) and a PNG of both against time. A few
//! seconds per episode.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Parser;
use gate_render::{DistractorConfig, Renderer, RendererConfig};
use race_env::{DisturbanceReport, EvalConfig, Track};
use race_pipeline::models::{student_from, student_path_or_shipped, teacher_model_of};
use race_pipeline::plot::{Panel, Series, line_panels};
use race_pipeline::registry::Registry;
use race_pipeline::sensitivity::{SensitivityEpisode, along_clean_flight, binned_mean};
use race_pipeline::tables::HELD_OUT_PLACEMENTS;
use serde::Serialize;

/// Where a disturbance moves the student's action along its clean flight.
#[derive(Parser)]
struct Cli {
    /// Track: circle, figure8, splits, or a track TOML file.
    #[arg(long, default_value = "splits")]
    track: String,
    /// A student checkpoint or ensemble file instead of the shipped one.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Blue boxes in the disturbed views.
    #[arg(long, default_value_t = 0)]
    blue_boxes: usize,
    /// Random objects in the disturbed views.
    #[arg(long, default_value_t = 0)]
    random_objects: usize,
    /// Hue shift of the disturbed views (fraction of the wheel).
    #[arg(long, default_value_t = 0.0)]
    hue: f32,
    /// Brightness factor of the disturbed views.
    #[arg(long, default_value_t = 1.0)]
    brightness: f32,
    /// The tables' run whose distractor placement and env seeds to use.
    #[arg(long, default_value_t = 0)]
    placement: u64,
    /// Episodes (`reproduce`'s 10 per run).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// First env seed and placement offset (`reproduce --seed`; by default the
    /// selection draw 0, not the held-out tables' draw).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Steps at most (50 Hz).
    #[arg(long, default_value_t = 3000)]
    max_steps: usize,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out_dir: PathBuf,
}

#[derive(Serialize)]
struct Output {
    command: String,
    track: String,
    student: String,
    teacher: String,
    disturbance: String,
    distractor_seed: u64,
    env_seed: u64,
    /// 0.1 s bins: (bin centre s, mean deviation).
    deviation_by_time: Vec<(f64, f64)>,
    /// 0.1 s bins: (bin centre s, mean clean imitation error).
    imitation_error_by_time: Vec<(f64, f64)>,
    episodes: Vec<SensitivityEpisode>,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let registry = Registry::shipped()?;
    let track = Track::load(&cli.track)?;
    let spath = student_path_or_shipped(&registry, cli.weights.as_deref(), &track.name)?;
    let mut eval = EvalConfig::for_track(track.clone());
    eval.episodes = cli.episodes;
    eval.seed = cli.seed + cli.placement * cli.episodes as u64;
    let distractor_seed = HELD_OUT_PLACEMENTS + cli.seed + cli.placement;
    let mut disturbed = eval.clone();
    disturbed.render.brightness = cli.brightness;
    disturbed.render.hue_shift = cli.hue;
    disturbed.distractors = DistractorConfig {
        blue_boxes: cli.blue_boxes,
        random_objects: cli.random_objects,
        seed: distractor_seed,
    };
    let Some(disturbance) = DisturbanceReport::of(&disturbed).label() else {
        bail!(
            "no disturbance: give --blue-boxes, --random-objects, --hue or --brightness (else both copies see the same images)"
        );
    };
    let mut student = student_from(&registry, &spath)?;
    let mut shadow = student_from(&registry, &spath)?;
    let (tpath, mut teacher) = teacher_model_of(&registry, &spath)?;
    // The camera renders at the student's encoder's image size.
    let camera = student.student.camera();
    eval.env.camera = camera;
    disturbed.env.camera = camera;
    let renderer_config = RendererConfig {
        camera,
        ..Default::default()
    };
    let mut r_clean = Renderer::new(renderer_config)?;
    let mut r_dist = Renderer::new(renderer_config)?;
    println!("{}; disturbed copy: {disturbance}", student.describe());
    let episodes = along_clean_flight(
        &mut student.student,
        &mut shadow.student,
        &mut teacher,
        &eval,
        &disturbed,
        &mut r_clean,
        &mut r_dist,
        cli.max_steps,
    )?;
    let dev = binned_mean(&episodes, 0.1, |s| s.deviation);
    let imit = binned_mean(&episodes, 0.1, |s| s.imitation_error);
    println!("| time (s) | deviation under the disturbance | clean imitation error |");
    println!("|---|---|---|");
    let dev_half = binned_mean(&episodes, 0.5, |s| s.deviation);
    let imit_half = binned_mean(&episodes, 0.5, |s| s.imitation_error);
    for ((t, d), (_, e)) in dev_half.iter().zip(&imit_half) {
        println!("| {:.1}–{:.1} | {d:.3} | {e:.3} |", t - 0.25, t + 0.25);
    }
    for (k, e) in episodes.iter().enumerate() {
        println!("episode {k}: clean flight {}", e.end);
    }
    let slug = disturbance.replace([' ', ','], "-").replace("--", "-");
    std::fs::create_dir_all(&cli.out_dir)?;
    let json = cli
        .out_dir
        .join(format!("action_sensitivity-{}-{slug}.json", track.name));
    let png = json.with_extension("png");
    line_panels(
        &png,
        &[Panel {
            title: format!(
                "{}: action deviation under {disturbance} along the clean flight (placement {})",
                track.name, cli.placement
            ),
            x_label: "time since start (s)".into(),
            y_label: "L2 distance of normalised actions".into(),
            series: vec![
                Series::new(format!("disturbed − clean ({disturbance})"), dev.clone()),
                Series::new("clean student − teacher", imit.clone()),
            ],
        }],
        900,
        420,
    )?;
    let out = Output {
        command: race_pipeline::manifest::command_line(),
        track: track.name.clone(),
        student: spath.display().to_string(),
        teacher: tpath.display().to_string(),
        disturbance,
        distractor_seed,
        env_seed: eval.seed,
        deviation_by_time: dev,
        imitation_error_by_time: imit,
        episodes,
    };
    std::fs::write(&json, serde_json::to_string_pretty(&out)?)?;
    println!("wrote {}, {}", json.display(), png.display());
    Ok(())
}
