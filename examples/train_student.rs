//! Distil the state-based teacher into the vision student (DAgger) from a
//! recipe.
//!
//! `cargo run --release --example train_student -- --recipe student-circle-unseen [--rounds N] [--out P] [--force] [--save-rounds DIR]`
//!
//! `--recipe` takes a recipe file (`configs/recipes/*.toml`) or a
//! registered model's name (its recipe); every field can be overridden by
//! its flag (`--help` lists them). The loop is
//! `race_pipeline::train::student` (renderer in the loop, per-round
//! evaluation and robustness probes; the kept round with its model card at
//! `--out`, default `runs/<recipe>.safetensors`, once every round has run;
//! the best round so far at `<out>.partial.safetensors` while it runs; CSV
//! beside it). The
//! shipped default recipes `student-<track>-unseen` keep every tested
//! disturbance out of training and model selection, as in the paper; the
//! recipes `student-<track>` show the student the test disturbances' kinds
//! at other placements ("disturbances seen"). A round of a circle recipe
//! takes about 95 s on two cores; `--grad-shards 2` computes each
//! minibatch's gradients in two slices side by side
//! (`policy_tcn::imitation_grads`), 56–63 s: each update equal up to
//! rounding, so not the one-slice run bit for bit.
//!
//! An ensemble recipe (`member_recipe` and `seeds`,
//! `race_pipeline::recipe::EnsembleRecipe`, e.g.
//! `student-splits-unseen-ensemble`) trains one member per seed beside
//! `--out` (default `runs/<recipe>.toml`), keeps members already trained
//! with that card (an interrupted member, which left only its `.partial`
//! checkpoint, is trained again), and writes the ensemble file `--out` that `race` and
//! `reproduce` fly with the members' mean action. `--jobs N` trains up to
//! N members side by side, each on a thread pool of its own: the same
//! members, sooner on two cores than one after another with
//! `--grad-shards 2` (three circle members' first rounds took 98 s side by
//! side, one alone in two slices 40–46 s).

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use race_env::EvalReport;
use race_pipeline::recipe::{EnsembleRecipe, StudentOverrides, StudentRecipe, load, recipe_path};
use race_pipeline::registry::Registry;
use race_pipeline::train::{default_out, log_path, student};

/// Distil a teacher into a vision student from a recipe.
#[derive(Parser)]
struct Cli {
    /// Recipe file, or the name of a registered model (its recipe).
    #[arg(long, default_value = "student-circle-unseen")]
    recipe: String,
    /// Checkpoint to write (default `runs/<recipe>[-<track>].safetensors`;
    /// for an ensemble recipe the ensemble file, `runs/<recipe>.toml`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Overwrite an existing checkpoint (an ensemble: retrain members
    /// whose card is not the recipe's).
    #[arg(long)]
    force: bool,
    /// Also write every round's weights and card to this directory
    /// (`round-<r>.safetensors`), to compare selection rules afterwards.
    #[arg(long)]
    save_rounds: Option<PathBuf>,
    /// An ensemble recipe: train up to this many members side by side,
    /// each with its own thread pool (members equal to those trained one
    /// after another; on two cores, with `--jobs 3` and one gradient
    /// slice each a member's round took 0.71–0.82 of one alone with
    /// `--grad-shards 2`).
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    #[command(flatten)]
    overrides: StudentOverrides,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let registry = Registry::shipped()?;
    let file = recipe_path(&cli.recipe, &registry)?;
    if EnsembleRecipe::is_ensemble_file(&file) {
        let out = cli.out.unwrap_or_else(|| {
            default_out(&file, cli.overrides.track.as_deref()).with_extension("toml")
        });
        println!("ensemble recipe {} -> {}", file.display(), out.display());
        let members = student::train_ensemble(
            &file,
            &cli.overrides,
            &registry,
            &out,
            cli.save_rounds.as_deref(),
            cli.force,
            cli.jobs,
        )?;
        println!("{} members -> {}", members.len(), out.display());
        return Ok(());
    }
    if cli.jobs != 1 {
        anyhow::bail!(
            "--jobs {} trains an ensemble's members side by side; {} is a single student's recipe",
            cli.jobs,
            file.display()
        );
    }
    let recipe: StudentRecipe = load(&file, &cli.overrides)?;
    let out = cli
        .out
        .unwrap_or_else(|| default_out(&file, cli.overrides.track.as_deref()));
    race_pipeline::cli::check_checkpoint_out(&out, cli.force)?;
    println!("recipe {} -> {}", file.display(), out.display());
    let o = student::train(
        &recipe,
        &registry,
        &out,
        &log_path(&out),
        cli.save_rounds.as_deref(),
    )?;
    if let Some(r) = o.best {
        println!("best round {} -> {}", o.best_round, out.display());
        println!("{}\n{}", EvalReport::markdown_header(), r.markdown_row());
    }
    Ok(())
}
