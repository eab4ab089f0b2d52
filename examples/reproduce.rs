//! Regenerate the paper's tables for our system.
//!
//! `cargo run --release --example reproduce [-- --quick] [--tracks circle,figure8,splits] [--seen | --student PATH] [--placements 8] [--table1-seeds 3]`
//!
//! Tables I–III and the drift figure from the shipped weights (each track's
//! registered student, the teacher and encoder its model card names),
//! under the evaluation protocol, by `race_pipeline::tables` (its docs say
//! what every table holds): `results/tables.md`, `results/tables.json`
//! (every cell pooled over its runs, with its 95 % Wilson interval) and
//! `results/drift.png`. The shipped students are the paper's protocol (no
//! tested disturbance seen in training); `--seen` tables the
//! domain-randomised ones into `results/tables-seen.*`. `--student PATH`
//! (one track) evaluates that checkpoint instead — or an ensemble file
//! (`.toml` listing student checkpoints, flown with their mean action,
//! `race_pipeline::models::EnsembleFile`) — and writes
//! `results/tables-<name>.*`.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use race_pipeline::registry::{Registry, StudentSet};
use race_pipeline::tables::{TablesConfig, run};

/// Regenerate the paper's Tables I–III and drift figure.
#[derive(Parser)]
struct Cli {
    /// 3 episodes per run, at most 2 runs per cell, fewer noise and drift levels.
    #[arg(long)]
    quick: bool,
    /// Tracks, comma-separated (built-in names or TOML files).
    #[arg(long, value_delimiter = ',', default_value = "circle,figure8,splits")]
    tracks: Vec<String>,
    /// First env seed of every cell, and offset of the distractor placements:
    /// the held-out draw by default; compare candidates on the selection
    /// draws 0, 250, 500, 750 instead.
    #[arg(long, default_value_t = race_pipeline::tables::TABLES_DRAW)]
    seed: u64,
    /// Runs pooled per Table II and III cell (distractor placements, noise seeds).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..))]
    placements: u64,
    /// Start-jitter seeds pooled per Table I cell.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    table1_seeds: u64,
    /// A student checkpoint (or an ensemble `.toml` of them) to evaluate
    /// instead of the shipped one (one track).
    #[arg(long, conflicts_with = "seen")]
    student: Option<PathBuf>,
    /// Table the domain-randomised students ("disturbances seen") into
    /// `results/tables-seen.*` instead of the paper-protocol ones.
    #[arg(long)]
    seen: bool,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let cfg = TablesConfig {
        tracks: cli.tracks,
        quick: cli.quick,
        seed: cli.seed,
        placements: cli.placements,
        table1_seeds: cli.table1_seeds,
        student: cli.student,
        set: if cli.seen {
            StudentSet::Seen
        } else {
            StudentSet::Unseen
        },
    };
    run(&cfg, &Registry::shipped()?)?;
    Ok(())
}
