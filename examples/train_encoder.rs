//! Train the gate-detector image encoder (detection + BYOL) from a recipe.
//!
//! `cargo run --release --example train_encoder -- --recipe encoder [--epochs N] [--byol false] [--grad-shards S] [--out P] [--force]`
//!
//! Trains on the recipe's dataset (`data`, rendered by `encoder_dataset
//! --recipe` with the same recipe) with `race_pipeline::train::encoder`:
//! 10 % of every shard held out, detection metrics after every epoch,
//! weights and model card written after every epoch to `--out` (default
//! `runs/<recipe>.safetensors`), CSV beside it. Six epochs take about
//! 8 min here at 64 px; the 96-px `encoder-96-s1` took 924–1257 s, and
//! 477–489 s with `--grad-shards 2`: each batch's gradients in two slices side
//! by side (`byol_encoder::TrainConfig::grad_shards`), equal to one
//! slice's up to rounding, so not the one-slice run bit for bit.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use race_pipeline::recipe::{EncoderOverrides, EncoderRecipe, load, recipe_path};
use race_pipeline::registry::Registry;
use race_pipeline::train::{default_out, encoder, log_path};

/// Train an encoder from a recipe.
#[derive(Parser)]
struct Cli {
    /// Recipe file, or the name of a registered encoder (its recipe).
    #[arg(long, default_value = "encoder")]
    recipe: String,
    /// Checkpoint to write (default `runs/<recipe>.safetensors`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Overwrite an existing checkpoint.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    overrides: EncoderOverrides,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let registry = Registry::shipped()?;
    let file = recipe_path(&cli.recipe, &registry)?;
    let recipe: EncoderRecipe = load(&file, &cli.overrides)?;
    let out = cli.out.unwrap_or_else(|| default_out(&file, None));
    race_pipeline::cli::check_checkpoint_out(&out, cli.force)?;
    println!("recipe {} -> {}", file.display(), out.display());
    if let Some(m) = encoder::train(&recipe, &out, &log_path(&out))? {
        println!(
            "held-out AP50 {:.3} P {:.3} R {:.3} corner error {:.2} px",
            m.ap50, m.precision, m.recall, m.corner_error_px
        );
    }
    Ok(())
}
