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

use anyhow::{Context, Result};
use clap::Parser;
use quad_dynamics::QuadParams;
use race_env::Track;
use race_pipeline::plot::{Panel, Series, line_panels, speed_trajectory_png, track_gates};
use race_planner::{Initialisation, PlannerConfig, Sample, plan};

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
    std::fs::write(&json, serde_json::to_string(&p)?)
        .with_context(|| format!("writing {}", json.display()))?;
    println!("wrote {}", json.display());
    let png = args
        .out_dir
        .join(format!("time-optimal-{}.png", track.name));
    let points: Vec<[f32; 3]> = p
        .samples
        .iter()
        .map(|s| s.pos_m.map(|v| v as f32))
        .collect();
    let speed: Vec<f32> = p.samples.iter().map(|s| s.speed_m_s as f32).collect();
    speed_trajectory_png(
        &png,
        &format!(
            "{}: minimum-time lap {:.3} s, speed {:.1}–{:.1} m/s (blue → red)",
            track.name,
            p.lap_time_s,
            speed.iter().copied().fold(f32::INFINITY, f32::min),
            p.max_speed_m_s
        ),
        &track_gates(&track),
        &points,
        &speed,
        track.world_box.min_m,
        track.world_box.max_m,
    )?;
    let controls = args
        .out_dir
        .join(format!("time-optimal-{}-controls.png", track.name));
    let series = |f: &dyn Fn(&Sample) -> f64, name: &str| {
        Series::new(name, p.samples.iter().map(|s| (s.t_s, f(s))).collect())
    };
    let panels = [
        Panel {
            title: "rotor thrust commands".into(),
            x_label: "t (s)".into(),
            y_label: "N".into(),
            series: (0..4)
                .map(|i| series(&|s| s.rotor_thrust_cmd_n[i], &format!("rotor {i}")))
                .collect(),
        },
        Panel {
            title: "body rates".into(),
            x_label: "t (s)".into(),
            y_label: "rad/s".into(),
            series: ["roll", "pitch", "yaw"]
                .iter()
                .enumerate()
                .map(|(i, n)| series(&|s| s.body_rates_rad_s[i], n))
                .collect(),
        },
    ];
    line_panels(&controls, &panels, 900, 600)?;
    println!("wrote {} and {}", png.display(), controls.display());
    Ok(())
}
