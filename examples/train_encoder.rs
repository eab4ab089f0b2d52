//! Train the gate-detector image encoder with detection + BYOL.
//!
//! `cargo run --release --example train_encoder [-- --data data/encoder] [--epochs 6] [--batch 64] [--seed 0] [--no-byol] [--out models/encoder.safetensors]`
//!
//! Reads the dataset written by `encoder_dataset`, holds out the last 10 %
//! of every shard (contiguous stretches of flight, so held-out images are
//! not neighbours of training frames), and trains `byol_encoder::Trainer`:
//! two augmented views per image (random convolution, cutout-color),
//! detection loss on both, BYOL between them (`--no-byol`: detection only,
//! the ablation, written to `models/encoder-nobyol.safetensors`). After
//! every epoch it measures AP50 / precision / recall on up to 3000 held-out
//! images, appends a row to `results/train_<checkpoint stem>.csv` and
//! saves the checkpoint with a manifest (command, seed, git revision,
//! dataset, wall time, metrics). A non-finite loss stops training with an
//! error and leaves the last good checkpoint in place.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::io::Write;
use std::time::Instant;

use anyhow::{Context, Result};
use byol_encoder::{
    Dataset, DatasetManifest, DetectionMetrics, EncoderConfig, StepLosses, TrainConfig, Trainer,
    evaluate_detection,
};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::rngs::SmallRng;
use rand::seq::SliceRandom;
use serde::Serialize;
use race_pipeline::cli::Flags;
use race_pipeline::manifest::{command_line, git_revision};

#[derive(Serialize)]
struct Manifest {
    command: String,
    seed: u64,
    git_revision: String,
    dataset_dir: String,
    dataset: DatasetManifest,
    train_images: usize,
    heldout_images: usize,
    epochs_done: usize,
    steps: usize,
    wall_time_s: f64,
    encoder: EncoderConfig,
    training: TrainConfig,
    /// Detection on the dataset's held-out images (clean ones for a clean
    /// dataset; the name predates `encoder_dataset --distractor-prob`, whose
    /// held-out images hold distractors in the same share as the rest).
    heldout_clean: DetectionMetrics,
}

fn main() -> Result<()> {
    let flags = Flags::parse(&["data", "epochs", "batch", "seed", "no-byol", "out", "force"])?;
    let data_dir = flags.get("data").unwrap_or("data/encoder").to_string();
    let epochs: usize = flags.parse_or("epochs", 6)?;
    let seed: u64 = flags.parse_or("seed", 0)?;
    let byol = !flags.has("no-byol");
    let out = flags.get("out").map(String::from).unwrap_or(if byol {
        "models/encoder.safetensors".into()
    } else {
        "models/encoder-nobyol.safetensors".into()
    });
    race_pipeline::cli::check_checkpoint_out(&out, flags.has("force"))?;
    let cfg = TrainConfig {
        batch: flags.parse_or("batch", 64)?,
        byol_weight: if byol { 1.0 } else { 0.0 },
        ..Default::default()
    };
    let (ds, ds_manifest) = Dataset::load(&data_dir).with_context(|| {
        format!("run `cargo run --release --example encoder_dataset -- --out {data_dir}` first")
    })?;
    let enc_cfg = EncoderConfig {
        image_size: ds.image_size,
        ..Default::default()
    };
    // Held out: the last 10 % of every shard.
    let mut train_idx = Vec::new();
    let mut held_idx = Vec::new();
    let mut start = 0;
    for &count in &ds_manifest.shard_counts {
        let cut = start + count - count / 10;
        train_idx.extend(start..cut);
        held_idx.extend(cut..start + count);
        start += count;
    }
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut eval_idx = held_idx.clone();
    eval_idx.shuffle(&mut rng);
    eval_idx.truncate(3000);
    eval_idx.sort_unstable();
    let il = ds.image_len();
    let eval_images: Vec<u8> = eval_idx
        .iter()
        .flat_map(|&i| ds.image(i).iter().copied())
        .collect();
    let eval_truth: Vec<_> = eval_idx
        .iter()
        .map(|&i| ds.labels.truth[i].clone())
        .collect();
    let steps_per_epoch = train_idx.len() / cfg.batch;
    let total_steps = steps_per_epoch * epochs;
    println!(
        "dataset {data_dir}: {} images ({} train, {} held out, {} evaluated); {epochs} epochs × {steps_per_epoch} steps of {} (BYOL {byol})",
        ds.len(),
        train_idx.len(),
        held_idx.len(),
        eval_idx.len(),
        cfg.batch
    );
    let mut trainer = Trainer::new(enc_cfg.clone(), cfg.clone(), total_steps, seed)?;
    std::fs::create_dir_all("results")?;
    let stem = std::path::Path::new(&out)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("encoder");
    let csv_path = format!("results/train_{stem}.csv");
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(&csv_path).with_context(|| format!("creating {csv_path}"))?,
    );
    writeln!(
        csv,
        "epoch,steps,loss,detection,objectness,boxes,corners,byol,tau,ap50,precision,recall,corner_error_px,images_per_s,wall_s"
    )?;
    let bar = ProgressBar::new(total_steps as u64);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] {pos}/{len} steps {msg}",
    )?);
    let t0 = Instant::now();
    let mut batch_x = vec![0f32; cfg.batch * il];
    let mut last: Option<DetectionMetrics> = None;
    for epoch in 0..epochs {
        train_idx.shuffle(&mut rng);
        let mut sum = StepLosses::default();
        let te = Instant::now();
        for b in 0..steps_per_epoch {
            let idx = &train_idx[b * cfg.batch..(b + 1) * cfg.batch];
            for (k, &i) in idx.iter().enumerate() {
                for (d, s) in batch_x[k * il..(k + 1) * il].iter_mut().zip(ds.image(i)) {
                    *d = *s as f32 / 255.0;
                }
            }
            let truth: Vec<_> = idx.iter().map(|&i| ds.labels.truth[i].clone()).collect();
            let l = match trainer.step(&batch_x, &truth) {
                Ok(l) => l,
                Err(e) => {
                    bar.abandon();
                    anyhow::bail!("training stopped: {e} (last good checkpoint: {out})");
                }
            };
            sum.total += l.total;
            sum.detection += l.detection;
            sum.objectness += l.objectness;
            sum.boxes += l.boxes;
            sum.corners += l.corners;
            sum.byol += l.byol;
            sum.tau = l.tau;
            bar.inc(1);
            if b % 10 == 0 {
                bar.set_message(format!(
                    "epoch {} det {:.3} byol {:.3} {:.0} img/s",
                    epoch + 1,
                    l.detection,
                    l.byol,
                    ((b + 1) * cfg.batch) as f64 / te.elapsed().as_secs_f64()
                ));
            }
        }
        let ips = (steps_per_epoch * cfg.batch) as f64 / te.elapsed().as_secs_f64();
        let m = evaluate_detection(
            trainer.encoder(),
            &eval_images,
            &eval_truth,
            &cfg.detection,
            256,
        )?;
        let k = steps_per_epoch.max(1) as f32;
        writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{:.1},{:.1}",
            epoch + 1,
            trainer.steps(),
            sum.total / k,
            sum.detection / k,
            sum.objectness / k,
            sum.boxes / k,
            sum.corners / k,
            sum.byol / k,
            sum.tau,
            m.ap50,
            m.precision,
            m.recall,
            m.corner_error_px,
            ips,
            t0.elapsed().as_secs_f64()
        )?;
        csv.flush()?;
        let line = format!(
            "epoch {}: det {:.3} byol {:.3} | held-out AP50 {:.3} P {:.3} R {:.3} corner err {:.2} px | {ips:.0} img/s",
            epoch + 1,
            sum.detection / k,
            sum.byol / k,
            m.ap50,
            m.precision,
            m.recall,
            m.corner_error_px
        );
        if bar.is_hidden() {
            println!("{line}");
        } else {
            bar.println(line);
        }
        let manifest = Manifest {
            command: command_line(),
            seed,
            git_revision: git_revision(),
            dataset_dir: data_dir.clone(),
            dataset: ds_manifest.clone(),
            train_images: train_idx.len(),
            heldout_images: held_idx.len(),
            epochs_done: epoch + 1,
            steps: trainer.steps(),
            wall_time_s: t0.elapsed().as_secs_f64(),
            encoder: enc_cfg.clone(),
            training: cfg.clone(),
            heldout_clean: m,
        };
        // Weights, configuration and card in one file, written as one unit.
        let card = serde_json::to_string_pretty(&manifest)?;
        trainer.encoder().save_with_card(&out, Some(&card))?;
        last = Some(m);
    }
    bar.finish();
    println!(
        "trained {} steps in {:.0} s -> {out}; held-out: {:?}",
        trainer.steps(),
        t0.elapsed().as_secs_f64(),
        last
    );
    Ok(())
}
