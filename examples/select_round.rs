//! Applies the student selection rules to the rounds a run saved.
//!
//! `cargo run --release --example select_round -- --rounds runs/<name>-rounds [--json P]`
//!
//! `train_student --save-rounds DIR` writes every round's weights and
//! card (`round-<r>.safetensors`). This reads them, and for the rounds
//! with the most clean successes flies the augmented-view probes of
//! `select = augmented` with the recipe each card records (30 episodes at
//! start seeds `seed` + 2000–2002, frames through the recipe's random
//! convolution and cutout-color; no test disturbance, none of the tables'
//! seeds), then prints which round each rule keeps: `clean` (most clean
//! successes, then the fastest clean lap) and `augmented` (most clean
//! successes, then most augmented-view successes, then the lap). A run
//! that already used `select = augmented` has the probes in its cards;
//! they are flown again and must agree. About 15 s per round probed here.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use gate_render::{Renderer, RendererConfig};
use race_env::EvalReport;
use race_pipeline::card::{CardDetails, CardRecipe, ModelCard};
use race_pipeline::registry::Registry;
use race_pipeline::train::student::{augmented_view_probes, keeps_over, saved_rounds};
use serde::Serialize;

/// Apply the student selection rules to a run's saved rounds.
#[derive(Parser)]
struct Cli {
    /// The directory `train_student --save-rounds` wrote.
    #[arg(long)]
    rounds: PathBuf,
    /// Where to write the per-round table as JSON (default
    /// `<rounds>/selection.json`).
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One saved round.
#[derive(Serialize)]
struct Round {
    round: usize,
    weights: PathBuf,
    clean_successes: usize,
    clean_lap_s: Option<f64>,
    /// Augmented-view successes of 30 (`None`: not probed, fewer clean successes than the best).
    augmented_successes: Option<usize>,
}

#[derive(Serialize)]
struct Selection {
    rounds: Vec<Round>,
    clean_rule_keeps: usize,
    augmented_rule_keeps: usize,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let registry = Registry::shipped()?;
    let mut saved = Vec::new();
    for (r, path) in saved_rounds(&cli.rounds)? {
        let card = ModelCard::read(&path)?;
        let Some(eval) = card.evaluation.clone() else {
            bail!("{}: the card has no clean evaluation", path.display());
        };
        let Some(CardRecipe::Student(recipe)) = card.recipe.clone() else {
            bail!("{}: the card records no student recipe", path.display());
        };
        // A run kept by this rule recorded the same probes in its cards.
        let recorded = match &card.details {
            CardDetails::Student(d) if d.select == "augmented" && !card.probes.is_empty() => {
                Some(card.probes.iter().map(|p| p.successes).sum::<usize>())
            }
            _ => None,
        };
        saved.push((r, path, eval, recipe, recorded));
    }
    let most = saved.iter().map(|s| s.2.successes).max().unwrap_or(0);
    let mut renderer = Renderer::new(RendererConfig::default())?;
    let mut rounds = Vec::new();
    let (mut clean, mut augmented): (Option<(EvalReport, usize, usize)>, Option<_>) = (None, None);
    for (r, path, eval, recipe, recorded) in saved {
        let aug = if eval.successes == most {
            let probes = augmented_view_probes(&recipe, &registry, &path, &mut renderer)?;
            let ok = probes.iter().map(|p| p.successes).sum::<usize>();
            if let Some(rec) = recorded
                && rec != ok
            {
                bail!(
                    "{}: the card records {rec} augmented-view successes, flown again {ok}",
                    path.display()
                );
            }
            Some(ok)
        } else {
            None
        };
        println!(
            "round {r}: clean {}/{} lap {:?}, augmented views {}",
            eval.successes,
            eval.episodes,
            eval.lap_time_mean_s.map(|l| (l * 1000.0).round() / 1000.0),
            aug.map_or("–".to_string(), |a| format!("{a}/30"))
        );
        if keeps_over(&eval, 0, clean.as_ref().map(|(b, _, _)| (b, 0))) {
            clean = Some((eval.clone(), 0, r));
        }
        let a = aug.unwrap_or(0);
        if keeps_over(&eval, a, augmented.as_ref().map(|(b, bp, _)| (b, *bp))) {
            augmented = Some((eval.clone(), a, r));
        }
        rounds.push(Round {
            round: r,
            weights: path,
            clean_successes: eval.successes,
            clean_lap_s: eval.lap_time_mean_s,
            augmented_successes: aug,
        });
    }
    let sel = Selection {
        rounds,
        clean_rule_keeps: clean.map_or(0, |c| c.2),
        augmented_rule_keeps: augmented.map_or(0, |a| a.2),
    };
    println!(
        "clean rule keeps round {}; augmented rule keeps round {}",
        sel.clean_rule_keeps, sel.augmented_rule_keeps
    );
    let json = cli
        .json
        .unwrap_or_else(|| cli.rounds.join("selection.json"));
    std::fs::write(&json, serde_json::to_string_pretty(&sel)?)
        .with_context(|| format!("writing {}", json.display()))?;
    println!("wrote {}", json.display());
    Ok(())
}
