//! How well the image encoder detects gates and how stable its embedding is
//! under the paper's test-time disturbances, with and without BYOL.
//!
//! `cargo run --release --example encoder_report [-- --encoder encoder] [--ablation encoder-nobyol] [--out results/encoder]`
//!
//! `race_pipeline::encoder_report` documents what is measured (detection
//! AP50 per condition, embedding alignment, a linear probe, the t-SNE
//! figure); writes `<out>.json` and three PNGs.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use anyhow::Result;
use clap::Parser;
use race_pipeline::encoder_report::{ReportArgs, run};
use race_pipeline::registry::Registry;

/// Report on two image encoders under the paper's disturbances.
#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: ReportArgs,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    run(&Cli::parse().args, &Registry::shipped()?)
}
