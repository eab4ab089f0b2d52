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
use glam::Vec3;
use race_env::{BaselinePolicy, EvalConfig, EvalReport, Track, evaluate};
use vision_racing::cli::Flags;
use vision_racing::plot::{GateDraw, trajectories_png};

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
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "{}\n{}",
        EvalReport::markdown_header(),
        report.markdown_row()
    );
    for f in &report.failures {
        println!(
            "  episode {}: {} (target gate {}, t = {:.2} s)",
            f.episode, f.reason, f.gate_index, f.time_s
        );
    }
    println!("evaluated {} episodes in {wall:.2} s wall", report.episodes);
    std::fs::create_dir_all("results")?;
    let gates: Vec<GateDraw> = track
        .gates
        .iter()
        .map(|g| {
            let p = g.pose();
            GateDraw {
                center: g.position_m,
                axis: (p.rotation * Vec3::X).to_array(),
                half_width: 0.5 * g.opening_m + g.frame_width_m,
            }
        })
        .collect();
    let png = format!("results/baseline-{}.png", track.name);
    trajectories_png(
        &png,
        &format!("baseline on {}", track.name),
        &gates,
        &report.trajectories,
        track.world_box.min_m,
        track.world_box.max_m,
    )?;
    let json = format!("results/baseline-{}.json", track.name);
    report.trajectories.clear();
    std::fs::write(&json, serde_json::to_string_pretty(&report)?)?;
    println!("wrote {json}, {png}");
    Ok(())
}
