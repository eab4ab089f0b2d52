//! Take off, hover, flip, recover: the `quad-dynamics` simulator on its own.
//!
//! A geometric position controller lifts the agile_flight quadrotor from
//! 0.2 m to a 2 m hover, holds it, punches up, commands a full roll flip
//! through the body-rate interface at the airframe's 10 rad/s limit, then
//! hands back to the position controller to recover the hover point.
//!
//! `cargo run --release --example maneuver [-- --airframe agile_flight|flightmare|cpc]`
//!
//! Runs in well under a second. Writes `results/maneuver.csv` (time, phase,
//! position, roll/pitch/yaw, body rates, rotor thrusts) and
//! `results/maneuver.png` (those four groups against time), and prints a
//! summary.

use anyhow::Result;
use clap::Parser;

/// Fly the punch-and-flip manoeuvre with the position controller.
#[derive(Parser)]
struct Cli {
    /// Airframe preset (`quad_dynamics::QuadParams::preset`).
    #[arg(long, default_value = "agile_flight")]
    airframe: String,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    race_pipeline::maneuver::run(&Cli::parse().airframe)
}
