//! The baseline gate-to-gate controller through the paper's evaluation
//! protocol (10 episodes, start jittered by ±0.1 m per axis).
//!
//! `cargo run --release --example baseline [-- --track circle|figure8|splits|<file.toml>] [--episodes 10] [--seed 0]`
//!
//! Prints the markdown table row, writes `results/baseline-<track>.json`
//! (the `EvalReport`) and `results/baseline-<track>.png` (top and side views
//! of every episode's trajectory with the gates). Takes well under a second
//! after the build.

use anyhow::Result;
use clap::Parser;
use race_env::{BaselinePolicy, EvalConfig, Track, evaluate};
use race_pipeline::plot::report_outputs;

/// Fly the baseline controller through the evaluation protocol.
#[derive(Parser)]
struct Cli {
    /// Track: circle, figure8, splits, or a track TOML file.
    #[arg(long, default_value = "splits")]
    track: String,
    /// Episodes.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed of the start jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let track = Track::load(&cli.track)?;
    let mut cfg = EvalConfig::for_track(track.clone());
    cfg.episodes = cli.episodes;
    cfg.seed = cli.seed;
    cfg.record_trajectories = true;
    let mut policy = BaselinePolicy::new(&track, &cfg.env.airframe, Default::default())?;
    let t0 = std::time::Instant::now();
    let mut report = evaluate(&mut policy, &cfg)?;
    println!(
        "evaluated {} episodes in {:.2} s wall",
        report.episodes,
        t0.elapsed().as_secs_f64()
    );
    report_outputs(
        &track,
        &mut report,
        &format!("results/baseline-{}.png", track.name),
        &format!("results/baseline-{}.json", track.name),
    )
}
