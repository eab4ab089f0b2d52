//! What limits the vision student: how well the TCN imitates the teacher
//! from different inputs (image embedding + state, state alone, the
//! teacher's own gate observation + state) on held-out teacher flight.
//!
//! `cargo run --release --example student_probe [-- --track circle] [--variants vision,state-only]`
//!
//! `race_pipeline::probe` documents the variants; writes
//! `results/student_probe-<track>.json`. About 6 minutes here.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use anyhow::Result;
use clap::Parser;
use race_pipeline::probe::{ProbeArgs, run};
use race_pipeline::registry::Registry;

/// Fit the TCN student to teacher flight from different inputs.
#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: ProbeArgs,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    run(&Cli::parse().args, &Registry::shipped()?)
}
