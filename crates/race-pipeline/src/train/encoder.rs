//! Training of the gate-detector image encoder from an [`EncoderRecipe`]:
//! detection (objectness, boxes, corners) plus BYOL on the augmented
//! views (`byol_encoder::Trainer`), on the dataset `encoder_dataset`
//! renders. The last 10 % of every shard is held out; 3000 held-out images
//! are evaluated after every epoch (AP50, precision, recall, corner
//! error), and every epoch's weights are written with their
//! [`ModelCard`].

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use byol_encoder::{
    Dataset, DetectionMetrics, EncoderConfig, StepLosses, TrainConfig, Trainer, evaluate_detection,
};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::rngs::SmallRng;
use rand::seq::SliceRandom;

use crate::card::{
    CardDetails, CardRecipe, EncoderDetails, ModelCard, ModelKind, Parents, Provenance,
};
use crate::manifest::{command_line, git_revision};
use crate::recipe::EncoderRecipe;

/// The training and network settings of `recipe` (the network's image
/// size is the dataset's).
pub fn configs(recipe: &EncoderRecipe) -> (TrainConfig, EncoderConfig) {
    let mut train = TrainConfig {
        batch: recipe.batch,
        byol_weight: if recipe.byol { 1.0 } else { 0.0 },
        ..Default::default()
    };
    if let Some(r) = recipe.center_radius {
        train.detection.center_radius = r;
    }
    if let Some(p) = recipe.paste_prob {
        train.augment.paste_prob = p;
    }
    if let Some(p) = recipe.backdrop_prob {
        train.augment.backdrop_prob = p;
    }
    if let Some(p) = recipe.cutout_prob {
        train.augment.cutout_prob = p;
    }
    if let Some(n) = recipe.max_cutouts {
        train.augment.max_cutouts = n;
    }
    if let Some(px) = recipe.min_cutout_px {
        train.augment.min_cutout_px = px;
    }
    if let Some(px) = recipe.max_cutout_px {
        train.augment.max_cutout_px = px;
    }
    if let Some(p) = recipe.cutout_pixel_color_prob {
        train.augment.cutout_pixel_color_prob = p;
    }
    if let Some(p) = recipe.color_jitter_prob {
        train.augment.color_jitter_prob = p;
    }
    if let Some(p) = recipe.grayscale_prob {
        train.augment.grayscale_prob = p;
    }
    if let Some(b) = recipe.box_loss {
        train.detection.box_loss = b;
    }
    if let Some(b) = recipe.iou_objectness {
        train.detection.iou_objectness = b;
    }
    if let Some(k) = recipe.grad_shards {
        train.grad_shards = k;
    }
    let mut enc = EncoderConfig::default();
    if let Some(w) = recipe.width {
        enc = enc.scaled(w);
    }
    if let Some(n) = recipe.neck {
        enc.neck = n;
    }
    if let Some(d) = recipe.neck_depth {
        enc.neck_depth = d;
    }
    (train, enc)
}

/// Trains the encoder of `recipe` on its dataset, writing the weights and
/// card to `out` after every epoch and per-epoch metrics to `csv_path`.
/// Returns the last epoch's held-out detection metrics.
pub fn train(
    recipe: &EncoderRecipe,
    out: &Path,
    csv_path: &Path,
) -> Result<Option<DetectionMetrics>> {
    let (cfg, enc_default) = configs(recipe);
    let (data_dir, epochs, seed, byol) = (&recipe.data, recipe.epochs, recipe.seed, recipe.byol);
    let (ds, ds_manifest) = Dataset::load(data_dir).with_context(|| {
        format!("run `cargo run --release --example encoder_dataset -- --recipe <this recipe>` first (no dataset in {data_dir})")
    })?;
    let want = recipe.camera().width as usize;
    anyhow::ensure!(
        ds.image_size == want,
        "the dataset in {data_dir} is {0} × {0} px, the recipe's image_size is {want}: render it again with `encoder_dataset --recipe <this recipe>` (or give the recipe its own `data` directory)",
        ds.image_size
    );
    let enc_cfg = EncoderConfig {
        image_size: ds.image_size,
        ..enc_default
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
    let mut csv = super::create_log(csv_path)?;
    let command = command_line();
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
                    anyhow::bail!(
                        "training stopped: {e} (last good checkpoint: {})",
                        out.display()
                    );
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
        let card = ModelCard {
            schema_version: crate::card::CARD_SCHEMA_VERSION,
            kind: ModelKind::Encoder,
            track: None,
            parents: Parents::default(),
            recipe: Some(CardRecipe::Encoder(recipe.clone())),
            provenance: Provenance {
                command: command.clone(),
                seed,
                git_revision: git_revision(),
                renderer: None,
                wall_time_s: t0.elapsed().as_secs_f64(),
            },
            evaluation: None,
            probes: Vec::new(),
            details: CardDetails::Encoder(EncoderDetails {
                dataset_dir: data_dir.clone(),
                dataset: ds_manifest.clone(),
                train_images: train_idx.len(),
                heldout_images: held_idx.len(),
                epochs_done: epoch + 1,
                steps: trainer.steps(),
                encoder: enc_cfg.clone(),
                training: cfg.clone(),
                heldout: m,
            }),
        };
        // Weights, configuration and card in one file, written as one unit.
        trainer
            .encoder()
            .save_with_card(out, Some(&card.to_json()))?;
        last = Some(m);
    }
    bar.finish();
    println!(
        "trained {} steps in {:.0} s -> {}",
        trainer.steps(),
        t0.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(last)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recipe::{EncoderOverrides, Recipe, load};
    use crate::registry::Registry;

    /// `width` scales every backbone and neck channel count, and
    /// `center_radius`, `box_loss` and `iou_objectness` reach the detection
    /// settings; without them the defaults stand.
    #[test]
    fn width_and_detection_settings_reach_the_configs() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/recipes/encoder.toml");
        let base: EncoderRecipe = load(&file, &EncoderOverrides::default()).unwrap();
        let (train, enc) = configs(&base);
        assert_eq!(enc, EncoderConfig::default());
        assert_eq!(train.detection.center_radius, 0.0);
        let wide = EncoderRecipe {
            width: Some(2.0),
            center_radius: Some(1.0),
            ..base.clone()
        };
        let (train, enc) = configs(&wide);
        assert_eq!(enc.backbone_channels, [16, 32, 64, 128, 128]);
        assert_eq!(enc.neck_channels, 64);
        assert_eq!(
            enc.embedding_dim(),
            EncoderConfig::default().embedding_dim()
        );
        assert_eq!(train.detection.center_radius, 1.0);
        assert_eq!(enc.neck, byol_encoder::Neck::TopDown);
        let lateral = load::<EncoderRecipe, _>(
            &file.with_file_name("encoder-giou-lateral.toml"),
            &EncoderOverrides::default(),
        )
        .unwrap();
        assert_eq!(configs(&lateral).1.neck, byol_encoder::Neck::Lateral);
        assert_eq!(configs(&lateral).1.neck_depth, 1);
        let deep = EncoderRecipe {
            neck_depth: Some(2),
            ..lateral.clone()
        };
        assert_eq!(configs(&deep).1.neck_depth, 2);
        let no_32 = load::<EncoderRecipe, _>(
            &file.with_file_name("encoder-giou-top-down-16.toml"),
            &EncoderOverrides::default(),
        )
        .unwrap();
        assert_eq!(configs(&no_32).1.neck, byol_encoder::Neck::TopDown16);
        assert_eq!(configs(&lateral).0.augment.backdrop_prob, 0.0);
        let backdrops = load::<EncoderRecipe, _>(
            &file.with_file_name("encoder-giou-lateral-backdrops.toml"),
            &EncoderOverrides::default(),
        )
        .unwrap();
        let (train, enc) = configs(&backdrops);
        assert_eq!(train.augment.backdrop_prob, 0.5);
        assert_eq!(enc, configs(&lateral).1);
        // The GIoU recipe: box loss, IoU-aware objectness and width reach
        // the configs, the rest is the clean recipe's; a flag overrides.
        let giou_file = file.with_file_name("encoder-giou.toml");
        let giou: EncoderRecipe = load(&giou_file, &EncoderOverrides::default()).unwrap();
        let (train, enc) = configs(&giou);
        assert_eq!(enc, EncoderConfig::default().scaled(1.5));
        assert_eq!(train.detection.box_loss, byol_encoder::BoxLoss::Giou);
        assert!(train.detection.iou_objectness);
        let over = EncoderOverrides {
            iou_objectness: Some(false),
            ..Default::default()
        };
        let (train, _) = configs(&load::<EncoderRecipe, _>(&giou_file, &over).unwrap());
        assert!(!train.detection.iou_objectness);
        assert_eq!(
            EncoderRecipe {
                box_loss: None,
                iou_objectness: None,
                width: None,
                ..giou
            },
            base
        );
        let bad = EncoderRecipe {
            width: Some(0.0),
            ..base
        };
        let err = bad.validate().unwrap_err().to_string();
        assert!(err.contains("width"), "{err}");
    }

    /// Each shipped encoder's recipe derives the settings its card
    /// recorded, and names the dataset (size, seed, distractors, flight
    /// teachers) the card's dataset manifest recorded.
    #[test]
    fn the_shipped_recipes_reproduce_their_cards() {
        let r = Registry::shipped().unwrap();
        let mut n = 0;
        for e in r.entries().iter().filter(|e| e.kind == ModelKind::Encoder) {
            let recipe: EncoderRecipe = load(&r.recipe(e), &EncoderOverrides::default()).unwrap();
            let card = ModelCard::read(r.weights(e)).unwrap();
            let CardDetails::Encoder(d) = &card.details else {
                panic!("{}: not an encoder card", e.name)
            };
            let (train, enc) = configs(&recipe);
            assert_eq!(train, d.training, "{}: training", e.name);
            assert_eq!(
                EncoderConfig {
                    image_size: d.encoder.image_size,
                    ..enc
                },
                d.encoder,
                "{}",
                e.name
            );
            assert_eq!(d.epochs_done, recipe.epochs, "{}", e.name);
            assert_eq!(d.dataset_dir, recipe.data, "{}", e.name);
            assert_eq!(card.provenance.seed, recipe.seed, "{}", e.name);
            let ds = &d.dataset;
            assert_eq!(ds.count, recipe.images, "{}", e.name);
            assert_eq!(ds.seed, recipe.dataset_seed, "{}", e.name);
            assert_eq!(ds.distractor_prob, recipe.distractor_prob, "{}", e.name);
            for track in ["circle", "figure8", "splits"] {
                let recorded = ds
                    .source
                    .split("; ")
                    .find_map(|s| s.strip_prefix(&format!("{track}: ")))
                    .unwrap();
                match recipe.flight_teacher(track) {
                    Some(t) => {
                        let p = r.resolve(t);
                        // A dataset records its flight teacher as the recipe
                        // names it (a registered name or `models/<name>`);
                        // datasets built by earlier code recorded the
                        // absolute path into the checkout they were built in.
                        let reference = recorded.strip_prefix("teacher ").unwrap_or("");
                        let reference = match reference.rfind("/models/") {
                            Some(i) if Path::new(reference).is_absolute() => &reference[i + 1..],
                            _ => reference,
                        };
                        assert!(
                            recorded.starts_with("teacher ") && r.resolve(reference) == p,
                            "{}: {track}: {recorded} vs {}",
                            e.name,
                            p.display()
                        );
                    }
                    None => assert!(recorded.starts_with("baseline"), "{}: {recorded}", e.name),
                }
            }
            n += 1;
        }
        // encoder, encoder-dist, encoder-nobyol, encoder-96-s1.
        assert_eq!(n, 4);
    }
}
