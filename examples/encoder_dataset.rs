//! Render the encoder's training set from a recipe: first-person images
//! with ground truth along teacher rollouts (and perturbed poses) on every
//! built-in track.
//!
//! `cargo run --release --example encoder_dataset -- --recipe encoder [--images N] [--data DIR]`
//!
//! The dataset half of an encoder recipe (`configs/recipes/encoder*.toml`:
//! `images`, `dataset_seed`, `flight_teachers`, `distractor_prob`, …;
//! `--help` lists the overrides), rendered by
//! `race_pipeline::train::dataset` into the recipe's `data` directory, with
//! a preview grid (ground-truth boxes in red) at
//! `results/encoder_dataset-preview.png`. 36 000 images take about 16 s.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Parser;
use race_pipeline::recipe::{EncoderOverrides, EncoderRecipe, load, recipe_path};
use race_pipeline::registry::Registry;

/// Render an encoder dataset from a recipe.
#[derive(Parser)]
struct Cli {
    /// Recipe file, or the name of a registered encoder (its recipe).
    #[arg(long, default_value = "encoder")]
    recipe: String,
    /// The preview grid's PNG.
    #[arg(long, default_value = "results/encoder_dataset-preview.png")]
    preview: PathBuf,
    #[command(flatten)]
    overrides: EncoderOverrides,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let registry = Registry::shipped()?;
    let file = recipe_path(&cli.recipe, &registry)?;
    let recipe: EncoderRecipe = load(&file, &cli.overrides)?;
    println!("recipe {} -> {}", file.display(), recipe.data);
    race_pipeline::train::dataset::generate(
        &recipe,
        &registry,
        Path::new(&recipe.data),
        Some(&cli.preview),
    )?;
    Ok(())
}
