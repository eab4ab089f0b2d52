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
//! with the gates; rotor thrusts and body rates over time).

use anyhow::{Context, Result};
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
    println!(
        "{}: lap {:.3} s (point-mass bound {:.3} s, ratio {:.3}), max speed {:.1} m/s",
        p.track,
        p.lap_time_s,
        p.point_mass_bound_s,
        p.lap_time_s / p.point_mass_bound_s,
        p.max_speed_m_s
    );
    println!(
        "solver: {} after {} SCP iterations ({} Clarabel iterations), point mass {} after {}; {} keep-out rounds, {} keep-outs; {:.1} s wall",
        p.solver_status,
        p.iterations,
        p.solver_iterations,
        p.point_mass_report.status,
        p.point_mass_report.iterations,
        p.keep_out_rounds,
        p.keep_outs,
        p.wall_time_s
    );
    let v = &p.validation;
    println!(
        "replay: {} ({} gates), judged lap {:?} s, max position error {:.4} m, closest frame {:.3} m, min gate clearance {:?}",
        v.end,
        v.gates_passed,
        v.judged_lap_time_s,
        v.max_position_error_m,
        v.closest_frame_m,
        v.min_gate_clearance_m
    );
    std::fs::create_dir_all(&args.out_dir)?;
    let json = args
        .out_dir
        .join(format!("time-optimal-{}.json", track.name));
    std::fs::write(&json, serde_json::to_string_pretty(&p)?)
        .with_context(|| format!("writing {}", json.display()))?;
    println!("wrote {}", json.display());
    Ok(())
}
