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
use race_env::{BaselinePolicy, EvalConfig, Track, evaluate};
use race_pipeline::cli::Flags;
use race_pipeline::plot::report_outputs;

fn main() -> Result<()> {
    let flags = Flags::parse(&["track", "episodes", "seed"])?;
    let track = Track::load(flags.get("track").unwrap_or("splits"))?;
    let mut cfg = EvalConfig::for_track(track.clone());
    cfg.episodes = flags.parse_or("episodes", 10usize)?;
    cfg.seed = flags.parse_or("seed", 0u64)?;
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
