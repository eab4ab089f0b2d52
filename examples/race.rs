//! The main job: fly the shipped policy through the evaluation protocol.
//!
//! `cargo run --release --example race [-- --track circle|figure8|splits|FILE.toml] [--policy student|teacher|baseline] [--weights PATH] [--blue-boxes 60] …`
//!
//! By default flies the shipped vision student of the track (from the
//! registry, `models/index.toml`, with the frozen encoder its model card
//! names): the camera is rendered for every env at every control step,
//! embedded, and the TCN acts on the history of embeddings and partial
//! state (no position, no gates). `--policy teacher` flies the teacher the
//! student was distilled from, `--policy baseline` the non-learned
//! controller, `--weights` another checkpoint. Runs the paper's protocol
//! (10 episodes, ±0.1 m start jitter), prints the markdown table, the
//! closest gate pass, the gate-in-view fraction and, when
//! `results/time-optimal-<track>.json` exists, the ratio to the
//! minimum-time lap; writes `results/race-<track>.json|png|gif`. The
//! disturbances of the paper's Tables II and III and its drift figure are
//! flags of the same run (`--help`). A few seconds after the build.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use gate_render::{Renderer, RendererConfig};
use race_env::{EvalConfig, Track, evaluate_with_renderer};
use race_pipeline::flight::{flight_gif, record_flight};
use race_pipeline::manifest::renderer_label;
use race_pipeline::optimal::read_time_optimal;
use race_pipeline::plot::report_outputs;
use race_pipeline::race::{PolicyChoice, choose_policy};
use race_pipeline::registry::Registry;

/// Fly a policy through the evaluation protocol.
#[derive(Parser)]
struct Cli {
    /// Track: circle, figure8, splits, or a track TOML file.
    #[arg(long, default_value = "circle")]
    track: String,
    /// Which policy flies.
    #[arg(long, value_enum, default_value_t = PolicyChoice::Student)]
    policy: PolicyChoice,
    /// A student or teacher checkpoint instead of the shipped one (for the
    /// student also an ensemble `.toml` of checkpoints, mean action).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Episodes.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed of the start jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Image brightness factor (Table II: 0.5, 0.8).
    #[arg(long, default_value_t = 1.0)]
    brightness: f32,
    /// Hue shift, fraction of the colour wheel (Table II: ±0.5).
    #[arg(long, default_value_t = 0.0)]
    hue: f32,
    /// Blue boxes placed around the track (Table II: 10, 60).
    #[arg(long, default_value_t = 0)]
    blue_boxes: usize,
    /// Random objects placed around the track (Table II: 10, 60).
    #[arg(long, default_value_t = 0)]
    random_objects: usize,
    /// Seed of the distractor placement.
    #[arg(long, default_value_t = 0)]
    distractor_seed: u64,
    /// Std of Gaussian noise on the sensed state (Table III).
    #[arg(long, default_value_t = 0.0)]
    state_noise: f32,
    /// Position drift of the state estimate (m/s; the drift figure).
    #[arg(long, default_value_t = 0.0)]
    drift: f32,
    /// Episode limit (s); default 60 s, or 0.5 s per metre on long tracks.
    #[arg(long)]
    time_limit: Option<f64>,
    /// Skip the GIF.
    #[arg(long)]
    no_gif: bool,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let registry = Registry::shipped()?;
    let track = Track::load(&cli.track)?;
    let mut cfg = EvalConfig::for_track(track.clone());
    cfg.episodes = cli.episodes;
    cfg.seed = cli.seed;
    cfg.render.brightness = cli.brightness;
    cfg.render.hue_shift = cli.hue;
    cfg.distractors.blue_boxes = cli.blue_boxes;
    cfg.distractors.random_objects = cli.random_objects;
    cfg.distractors.seed = cli.distractor_seed;
    cfg.env.disturbances.state_noise_std = cli.state_noise;
    cfg.env.disturbances.position_drift_m_s = cli.drift;
    cfg.env.max_episode_s = cli.time_limit.unwrap_or(track.eval_time_limit_s());
    cfg.record_trajectories = true;
    let chosen = choose_policy(
        &registry,
        &track,
        &cfg.env,
        cli.policy,
        cli.weights.as_deref(),
    )?;
    chosen.description.iter().for_each(|l| println!("{l}"));
    let mut policy = chosen.policy;
    if let Some(camera) = chosen.camera {
        cfg.env.camera = camera;
    }
    let mut renderer = Renderer::new(RendererConfig {
        camera: cfg.env.camera,
        ..Default::default()
    })?;
    println!("renderer: {}", renderer_label(&renderer));
    let mut report = evaluate_with_renderer(policy.as_mut(), &cfg, Some(&mut renderer))?;
    let name = &track.name;
    report_outputs(
        &track,
        &mut report,
        &format!("results/race-{name}.png"),
        &format!("results/race-{name}.json"),
    )?;
    println!(
        "next gate in view {:.0} % of steps",
        100.0 * report.gate_in_view_fraction
    );
    if let (Some(lap), Some(o)) = (report.lap_time_mean_s, read_time_optimal(&track)?) {
        let t = o.lap_time_s;
        println!(
            "lap {lap:.3} s = {:.3} x the minimum-time lap ({t:.3} s, {})",
            lap / t,
            o.source
        );
    }
    if !cli.no_gif {
        let steps = (cfg.env.max_episode_s.min(20.0) / cfg.env.dt_s) as usize;
        let flight = record_flight(policy.as_mut(), &cfg, &mut renderer, steps)?;
        let gif = format!("results/race-{name}.gif");
        flight_gif(&gif, &track, &flight, 3, cfg.env.dt_s)?;
        println!(
            "wrote {gif} ({} control steps, {})",
            flight.frames.len(),
            flight.end
        );
    }
    Ok(())
}
