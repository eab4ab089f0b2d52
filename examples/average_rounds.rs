//! Averages the weights of a student run's last rounds (stochastic weight
//! averaging over the DAgger rounds).
//!
//! `cargo run --release --example average_rounds -- --rounds runs/<name>-rounds [--last 4] --out runs/<name>-avg4.safetensors`
//!
//! `train_student --save-rounds DIR` writes every round's weights and
//! card. Successive rounds continue one another's training, and their
//! robustness under disturbances swings from round to round far more than
//! their clean laps do; the uniform average of the last rounds' weights
//! (`policy_tcn::TcnStudent::average`, the last round's input statistics)
//! is one checkpoint that needs no choice among them. It is flown through
//! the run's clean per-round evaluation (no test seed) and written with
//! the last round's card, that evaluation and the averaged rounds.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use gate_render::{Renderer, RendererConfig};
use race_pipeline::card::CardDetails;
use race_pipeline::registry::Registry;
use race_pipeline::train::student::average_saved_rounds;

/// Average the weights of a student run's last saved rounds.
#[derive(Parser)]
struct Cli {
    /// The directory `train_student --save-rounds` wrote.
    #[arg(long)]
    rounds: PathBuf,
    /// How many of the last rounds to average.
    #[arg(long, default_value_t = 4)]
    last: usize,
    /// Where to write the averaged student (`.safetensors`).
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing checkpoint at `--out`.
    #[arg(long)]
    force: bool,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    race_pipeline::cli::check_checkpoint_out(&cli.out, cli.force)?;
    let registry = Registry::shipped()?;
    let mut renderer = Renderer::new(RendererConfig::default())?;
    let card = average_saved_rounds(&cli.rounds, cli.last, &registry, &cli.out, &mut renderer)?;
    if let CardDetails::Student(s) = &card.details {
        println!("averaged rounds {:?}", s.averaged_rounds);
    }
    if let Some(e) = &card.evaluation {
        println!(
            "clean evaluation (the run's per-round seeds): {}/{} lap {:?}",
            e.successes, e.episodes, e.lap_time_mean_s
        );
    }
    println!("wrote {}", cli.out.display());
    Ok(())
}
