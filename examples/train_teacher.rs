//! Train the state-based teacher with PPO from a recipe.
//!
//! `cargo run --release --example train_teacher -- --recipe teacher-circle [--steps N] [--track my.toml] [--grad-shards S] [--out P] [--force]`
//!
//! `--recipe` takes a recipe file (`configs/recipes/*.toml`) or a
//! registered model's name (its recipe); every recipe field can be
//! overridden by its flag (`--help` lists them). The loop is
//! `race_pipeline::train::teacher`: periodic evaluation, best checkpoint
//! (weights and model card in one file, written atomically; an existing
//! file is never overwritten without `--force`) at `--out` (default
//! `runs/<recipe>.safetensors`), per-iteration CSV beside it. On this
//! 2-core machine one million env steps take 17–62 s (the machine's pace
//! varies by day); `--grad-shards 2` computes each PPO minibatch's
//! gradients in two slices side by side (`ppo::PpoConfig::grad_shards`,
//! equal up to rounding): 0.69–0.78 × the time of one slice on the Split-S
//! recipe.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use race_env::EvalReport;
use race_pipeline::recipe::{TeacherOverrides, TeacherRecipe, load, recipe_path};
use race_pipeline::registry::Registry;
use race_pipeline::train::{default_out, log_path, teacher};

/// Train a PPO teacher from a recipe.
#[derive(Parser)]
struct Cli {
    /// Recipe file, or the name of a registered model (its recipe).
    #[arg(long, default_value = "teacher-circle")]
    recipe: String,
    /// Checkpoint to write (default `runs/<recipe>[-<track>].safetensors`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Overwrite an existing checkpoint.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    overrides: TeacherOverrides,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let registry = Registry::shipped()?;
    let file = recipe_path(&cli.recipe, &registry)?;
    let recipe: TeacherRecipe = load(&file, &cli.overrides)?;
    let out = cli
        .out
        .unwrap_or_else(|| default_out(&file, cli.overrides.track.as_deref()));
    race_pipeline::cli::check_checkpoint_out(&out, cli.force)?;
    println!("recipe {} -> {}", file.display(), out.display());
    let o = teacher::train(&recipe, &registry, &out, &log_path(&out))?;
    println!("trained {} steps in {:.0} s", o.env_steps, o.wall_time_s);
    if o.stopped_early {
        println!(
            "stopped: {} evaluations without a better checkpoint since 10/10",
            recipe.patience
        );
    }
    match o.best {
        Some(r) => {
            println!(
                "best checkpoint at {} steps -> {}",
                o.best_at_env_steps,
                out.display()
            );
            println!("{}\n{}", EvalReport::markdown_header(), r.markdown_row());
            if let (Some(l), Some(b)) = (r.lap_time_mean_s, o.baseline_lap_time_s) {
                println!(
                    "lap {l:.2} s vs baseline {b:.2} s ({:+.0} %)",
                    100.0 * (l / b - 1.0)
                );
            }
        }
        None => println!(
            "no evaluation ran (fewer than {} iterations)",
            recipe.eval_every
        ),
    }
    Ok(())
}
