//! The minimum-time lap of a track for an airframe: the time-optimal
//! reference of Table I (multiple shooting of the full quadrotor model,
//! sequential convex programming on Clarabel, initialised from the
//! point-mass relaxation).
//!
//! `cargo run --release --example time_optimal -- --track circle|figure8|splits|<file.toml> [--airframe agile_flight|flightmare|cpc|<file.toml>] [--intervals-per-m 1.5]`
//!
//! Prints the lap time, the point-mass bound, the solver's status and the
//! validation replay; writes `results/time-optimal-<track>.json` (the
//! [`race_planner::TimeOptimalPlan`]: lap time, speeds, solver status and
//! iterations, wall time, bound, validation and the sampled trajectory) and
//! `results/time-optimal-<track>.png` (top and side views coloured by speed
//! with the gates) and `results/time-optimal-<track>-controls.png` (rotor
//! thrust commands and body rates over time). Takes 15–70 s per track here
//! (release build). Set `RACE_PLANNER_TRACE=1` to print every iteration.

use anyhow::Result;
use clap::Parser;
use quad_dynamics::QuadParams;
use race_env::Track;
use race_planner::{Initialisation, PlannerConfig, plan};

/// Command-line options.
#[derive(Parser, Debug)]
#[command(about = "Minimum-time lap of a track (the time-optimal reference)")]
struct Args {
    /// Built-in track (circle, figure8, splits) or a track TOML file.
    #[arg(long, default_value = "circle")]
    track: String,
    /// Airframe preset (agile_flight, flightmare, cpc) or an airframe TOML file.
    #[arg(long, default_value = "agile_flight")]
    airframe: String,
    /// Shooting intervals per metre of the gate-to-gate straight line.
    #[arg(long, default_value_t = 1.5)]
    intervals_per_m: f64,
    /// Initial guess of the quadrotor solve.
    #[arg(long, value_enum, default_value_t = Init::VelocityHeading)]
    init: Init,
    /// Leave the motor lag out of the model.
    #[arg(long)]
    no_motor_lag: bool,
    /// Leave the body-rate limits out of the model.
    #[arg(long)]
    no_rate_limits: bool,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out_dir: std::path::PathBuf,
}

/// The initialisations of [`Initialisation`].
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum Init {
    /// Heading along the point mass's velocity, its timing.
    VelocityHeading,
    /// The start's heading throughout, 15 % slower.
    FixedHeadingSlower,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let args = Args::parse();
    let track = Track::load(&args.track)?;
    let params = if args.airframe.ends_with(".toml") {
        QuadParams::from_toml_file(&args.airframe)?
    } else {
        QuadParams::preset(&args.airframe)?
    };
    let cfg = PlannerConfig {
        intervals_per_m: args.intervals_per_m,
        motor_lag: !args.no_motor_lag,
        body_rate_limits: !args.no_rate_limits,
        initialisation: match args.init {
            Init::VelocityHeading => Initialisation::VelocityHeading,
            Init::FixedHeadingSlower => Initialisation::FixedHeadingSlower,
        },
        ..Default::default()
    };
    let p = plan(&track, &params, &cfg)?;
    race_pipeline::optimal::report(&track, &p, &args.out_dir)?;
    Ok(())
}
