//! The paper's drift experiment: the state-based teacher's success rate as
//! simulated VIO position drift grows.
//!
//! `cargo run --release --example drift_sweep [-- --track circle|figure8|splits] [--episodes 10] [--levels 0,0.05,0.1,0.2,0.3,0.5,0.75,1.0]`
//!
//! For each drift rate (m/s) it runs the evaluation protocol (10 episodes,
//! ±0.1 m start jitter) with `Disturbances::position_drift_m_s` set: the
//! position the teacher observes walks away from the truth at that rate, in
//! a random direction per episode, as a visual-inertial odometry estimate
//! does. Prints the table and writes `results/drift-<track>.json` and
//! `results/drift-<track>.png` (success rate and lap time against drift).
//! Flies the track's registered teacher (`models/index.toml`); a few
//! seconds after the build.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use anyhow::{Context, Result};
use clap::Parser;
use race_env::{EvalConfig, EvalReport, Track, evaluate};
use race_pipeline::manifest::{command_line, git_revision, write_json};
use race_pipeline::plot::{Panel, Series, line_panels};
use serde::Serialize;

#[derive(Serialize)]
struct Row {
    drift_m_s: f32,
    success_rate: f64,
    report: EvalReport,
}

#[derive(Serialize)]
struct Sweep {
    command: String,
    git_revision: String,
    track: String,
    policy: String,
    rows: Vec<Row>,
}

/// The teacher's success rate against simulated position drift.
#[derive(Parser)]
struct Cli {
    /// Track: circle, figure8, splits, or a track TOML file.
    #[arg(long, default_value = "circle")]
    track: String,
    /// Episodes per level.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed of the start jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Drift rates (m/s), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,0.05,0.1,0.2,0.3,0.5,0.75,1.0"
    )]
    levels: Vec<f32>,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let track = Track::load(&cli.track)?;
    let (episodes, seed, levels) = (cli.episodes, cli.seed, cli.levels);
    if let Some(bad) = levels.iter().find(|l| !(l.is_finite() && **l >= 0.0)) {
        anyhow::bail!("--levels: drift rates must be finite and >= 0, got {bad}");
    }
    let registry = race_pipeline::registry::Registry::shipped()?;
    let weights = race_pipeline::models::shipped_teacher_path(&registry, &track.name)
        .with_context(|| format!("no teacher registered for `{}`", track.name))?;
    let mut teacher = race_pipeline::models::load_teacher(&weights)?;
    let weights = weights.display().to_string();
    println!("| drift (m/s) | success | lap time (s) |\n|---|---|---|");
    let mut rows = Vec::new();
    for &d in &levels {
        let mut cfg = EvalConfig::for_track(track.clone());
        cfg.episodes = episodes;
        cfg.seed = seed;
        cfg.env.disturbances.position_drift_m_s = d;
        let report = evaluate(&mut teacher, &cfg)?;
        let rate = report.successes as f64 / report.episodes as f64;
        println!(
            "| {d:.2} | {}/{} | {} |",
            report.successes,
            report.episodes,
            report.lap_time_mean_s.map_or("–".into(), |l| format!(
                "{l:.2} ± {:.2}",
                report.lap_time_std_s.unwrap_or(0.0)
            ))
        );
        rows.push(Row {
            drift_m_s: d,
            success_rate: rate,
            report,
        });
    }
    let png = format!("results/drift-{}.png", track.name);
    line_panels(
        &png,
        &[
            Panel {
                title: format!("teacher on {}: success rate vs position drift", track.name),
                x_label: "drift (m/s)".into(),
                y_label: "success rate".into(),
                series: vec![Series::new(
                    "state-based teacher",
                    rows.iter()
                        .map(|r| (r.drift_m_s as f64, r.success_rate))
                        .collect(),
                )],
            },
            Panel {
                title: "lap time of the successful episodes".into(),
                x_label: "drift (m/s)".into(),
                y_label: "lap time (s)".into(),
                series: vec![Series::new(
                    "state-based teacher",
                    rows.iter()
                        .filter_map(|r| r.report.lap_time_mean_s.map(|l| (r.drift_m_s as f64, l)))
                        .collect(),
                )],
            },
        ],
        800,
        700,
    )?;
    let json = format!("results/drift-{}.json", track.name);
    write_json(
        &json,
        &Sweep {
            command: command_line(),
            git_revision: git_revision(),
            track: track.name.clone(),
            policy: weights,
            rows,
        },
    )?;
    println!("wrote {json}, {png}");
    Ok(())
}
