//! How well the image encoder detects gates and how stable its embedding is
//! under the paper's test-time disturbances, with and without BYOL.
//!
//! `names` labels the two encoders in the report and plots; `out` is
//! the prefix of the files written (`<out>.json`, `<out>-detection.png`, …),
//! so comparing other checkpoints leaves the shipped report alone.
//!
//! For each built-in track it renders fresh viewpoints along noisy flights
//! of the shipped teacher (a seed the dataset did not use) and one clean
//! lap of it, under each condition: clean; brightness 0.5 and 0.8; hue
//! −0.5 and +0.5; 10 and 60 blue boxes; 10 and 60 random objects (none of
//! which the encoder saw in training). It writes `results/encoder.json`:
//!
//! - detection AP50, precision and recall per condition (all tracks), and
//!   AP50 by gate size as COCO reports it ([`SIZE_BANDS`]: a gate of
//!   another size, and an unmatched detection of another size, is ignored),
//!   so the many tiny far gates do not hide how the near ones are detected,
//!   and beside it the gates of 8 px and more matched at IoU 0.3
//!   ([`LOOSE_IOU`]): a gate found but its box misplaced counts there;
//!   and the gates of 8 px and more scored only where wholly visible
//!   ([`VISIBLE_BAND`]), which separates the gates a distractor partly
//!   hides from those it only stands beside;
//! - embedding alignment along the lap: mean cosine similarity between the
//!   clean frame's embedding and the disturbed one's, per disturbance;
//!   beside it the similarity between embeddings of *different* poses
//!   (frames at least 0.5 s apart) — the separation the policy needs —
//!   and between a frame and its training augmentations; and the relative
//!   shift: how far a disturbance moves the embedding, over how far a change
//!   of pose (≥ 0.5 s) moves it;
//!
//! - among the distractors, AP50 of gates of 8 px and more with each view
//!   standardised by its clean view's statistics instead of its own: the
//!   share of the loss due to the per-image input standardisation alone;
//! - a linear probe: R² of ridge regression from z to the image position
//!   of the largest visible gate (how much position a read-out recovers);
//!
//! for the BYOL encoder and the detection-only ablation, plus four PNGs:
//! `encoder-detection.png` (AP50 per condition), `encoder-alignment.png`
//! (similarities), `encoder-tsne.png`, the paper's figure: a 2-D t-SNE
//! map per track of the lap's embeddings under each disturbance (orange)
//! against its training augmentation (blue): random convolution for hue and
//! brightness, cutout-color for blue boxes and random objects (computed on
//! one thread, so the same map on every run), and `encoder-views.png`, the
//! first encoder's detections (magenta, score ≥ the confidence threshold)
//! against the positive gates (green) on four viewpoints per track, clean,
//! hue +0.5 and among 60 blue boxes side by side.

use std::collections::BTreeMap;

use crate::manifest::{command_line, git_revision, write_json};
use crate::plot::{Panel, Series, bar_groups, scatter_grid};
use crate::rollout::{PoseSampler, lap_poses};
use anyhow::{Context, Result};
use byol_encoder::{
    AugmentConfig, DetectionConfig, DetectionMetrics, Encoder, MetricsAccumulator, augment_batch,
    decode,
};
use gate_render::{DistractorConfig, ImageBatch, Pose, RenderSettings, Renderer, RendererConfig};
use indicatif::ProgressBar;
use race_env::Track;
use serde::Serialize;

/// A test condition: name, brightness, hue shift, blue boxes, random objects.
struct Condition {
    name: &'static str,
    brightness: f32,
    hue: f32,
    blue_boxes: usize,
    objects: usize,
}

/// Gate-size bands of the AP by size: name and `[min, max)` of the
/// opening's larger side in the image (px, `byol_encoder::gate_size_px`),
/// in pixels of a 64 × 64 image: an encoder of another image size `S` is
/// scored on the bands scaled by `S / 64`, so a band holds the same gates
/// at every resolution.
pub const SIZE_BANDS: [(&str, f32, f32); 4] = [
    ("small (< 8 px)", 0.0, 8.0),
    ("medium (8–24 px)", 8.0, 24.0),
    ("large (≥ 24 px)", 24.0, f32::INFINITY),
    ("≥ 8 px", 8.0, f32::INFINITY),
];

/// A looser match beside the AP50 by size: the gates of [`SIZE_BANDS`]'s
/// last band (≥ 8 px) matched at this IoU instead of 0.5, which separates
/// finding a gate from placing its box (reported as the band
/// [`LOOSE_BAND`]).
pub const LOOSE_IOU: f32 = 0.3;

/// Name of the band of gates ≥ 8 px matched at [`LOOSE_IOU`].
pub const LOOSE_BAND: &str = "≥ 8 px, IoU 0.3";

/// Name of the band of gates ≥ 8 px scored only where wholly visible: the
/// whole frame in the image and nothing in front of it
/// (`byol_encoder::MetricsAccumulator::with_min_visible(1.0)`; a partly
/// hidden or cut-off gate is ignored there). Under the distractors it
/// separates missing the gates they partly hide from missing those in
/// plain view.
pub const VISIBLE_BAND: &str = "≥ 8 px, wholly visible";

/// The bands of the AP by size: [`SIZE_BANDS`], then [`LOOSE_BAND`] and
/// [`VISIBLE_BAND`].
fn band_names() -> impl Iterator<Item = &'static str> {
    SIZE_BANDS
        .iter()
        .map(|b| b.0)
        .chain([LOOSE_BAND, VISIBLE_BAND])
}

const CONDITIONS: [Condition; 9] = [
    Condition {
        name: "clean",
        brightness: 1.0,
        hue: 0.0,
        blue_boxes: 0,
        objects: 0,
    },
    Condition {
        name: "brightness 0.5",
        brightness: 0.5,
        hue: 0.0,
        blue_boxes: 0,
        objects: 0,
    },
    Condition {
        name: "brightness 0.8",
        brightness: 0.8,
        hue: 0.0,
        blue_boxes: 0,
        objects: 0,
    },
    Condition {
        name: "hue -0.5",
        brightness: 1.0,
        hue: -0.5,
        blue_boxes: 0,
        objects: 0,
    },
    Condition {
        name: "hue +0.5",
        brightness: 1.0,
        hue: 0.5,
        blue_boxes: 0,
        objects: 0,
    },
    Condition {
        name: "10 blue boxes",
        brightness: 1.0,
        hue: 0.0,
        blue_boxes: 10,
        objects: 0,
    },
    Condition {
        name: "60 blue boxes",
        brightness: 1.0,
        hue: 0.0,
        blue_boxes: 60,
        objects: 0,
    },
    Condition {
        name: "10 random objects",
        brightness: 1.0,
        hue: 0.0,
        blue_boxes: 0,
        objects: 10,
    },
    Condition {
        name: "60 random objects",
        brightness: 1.0,
        hue: 0.0,
        blue_boxes: 0,
        objects: 60,
    },
];

/// Columns of the figure of views with their detections
/// (`<out>-views.png`): the conditions shown side by side.
const VIEW_CONDITIONS: [&str; 3] = ["clean", "hue +0.5", "60 blue boxes"];

/// Rows of that figure per track: the first viewpoints whose clean view
/// holds a positive gate of 8 px or more.
const VIEW_ROWS_PER_TRACK: usize = 4;

/// Upscaling of each view in that figure.
const VIEW_SCALE: usize = 4;

/// One tile of the views figure: an RGB8 image, its positive gates' boxes
/// and the detections above the confidence threshold.
struct ViewTile {
    rgb: Vec<u8>,
    gates: Vec<[f32; 4]>,
    detections: Vec<[f32; 4]>,
}

/// Images `start..start + n` of `views` as the network's input, each
/// standardised with the mean and deviation of the same image of `stats`
/// (its clean view) rather than its own, as `GateEncoder::standardise`
/// computes them (over all pixels and channels, 1e-4 under the root).
fn standardised_with(
    views: &ImageBatch,
    stats: &ImageBatch,
    start: usize,
    n: usize,
    device: &candle_core::Device,
) -> Result<candle_core::Tensor> {
    let len = views.image_len();
    let mut y = Vec::with_capacity(n * len);
    for i in start..start + n {
        let clean: Vec<f32> = stats.view(i).iter().map(|&b| b as f32 / 255.0).collect();
        let mean = clean.iter().sum::<f32>() / len as f32;
        let var = clean.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / len as f32;
        let std = (var + 1e-4).sqrt();
        y.extend(
            views
                .view(i)
                .iter()
                .map(|&b| (b as f32 / 255.0 - mean) / std),
        );
    }
    Ok(candle_core::Tensor::from_vec(
        y,
        (n, views.height, views.width, 3),
        device,
    )?)
}

/// Draws the outline of `bbox` (pixels of the unscaled image) into an
/// RGB8 image of `w × h` scaled by `scale`, `thick` pixels wide.
fn draw_box(rgb: &mut [u8], w: usize, h: usize, bbox: [f32; 4], color: [u8; 3], thick: usize) {
    let clamp = |v: f32, hi: usize| (v.max(0.0) as usize).min(hi.saturating_sub(1));
    let (x0, y0) = (clamp(bbox[0], w), clamp(bbox[1], h));
    let (x1, y1) = (clamp(bbox[2], w), clamp(bbox[3], h));
    let mut put = |x: usize, y: usize| {
        if x < w && y < h {
            rgb[(y * w + x) * 3..][..3].copy_from_slice(&color);
        }
    };
    for t in 0..thick {
        for x in x0..=x1 {
            put(x, y0 + t);
            put(x, y1.saturating_sub(t));
        }
        for y in y0..=y1 {
            put(x0 + t, y);
            put(x1.saturating_sub(t), y);
        }
    }
}

/// Writes the tiles (`size × size` views) as a grid of `cols` columns
/// (`ImageBatch::save_grid_png`): each view enlarged
/// [`VIEW_SCALE`] times, the positive gates' boxes in green (just outside
/// their edges), the detections in magenta.
fn save_views_png(path: &str, tiles: &[ViewTile], cols: usize, size: usize) -> Result<()> {
    if tiles.is_empty() {
        return Ok(());
    }
    let rgb: Vec<u8> = tiles.iter().flat_map(|t| t.rgb.iter().copied()).collect();
    let mut big = ImageBatch::from_raw(tiles.len(), size, size, rgb)?.upscaled(VIEW_SCALE);
    let (w, h, len) = (big.width, big.height, big.image_len());
    let sc = VIEW_SCALE as f32;
    let scaled = |bb: &[f32; 4]| [bb[0] * sc, bb[1] * sc, bb[2] * sc - 1.0, bb[3] * sc - 1.0];
    for (t, img) in tiles.iter().zip(big.data.chunks_mut(len)) {
        // The gates' boxes 2 px outside their edge, so that a detection on
        // the same box shows beside it rather than over it.
        for g in &t.gates {
            let [x0, y0, x1, y1] = scaled(g);
            draw_box(
                img,
                w,
                h,
                [x0 - 3.0, y0 - 3.0, x1 + 3.0, y1 + 3.0],
                [40, 230, 60],
                2,
            );
        }
        for d in &t.detections {
            draw_box(img, w, h, scaled(d), [255, 0, 200], 2);
        }
    }
    let all: Vec<usize> = (0..tiles.len()).collect();
    big.save_grid_png(&all, cols, path)?;
    Ok(())
}

/// The t-SNE panels: (disturbance, its training augmentation).
const TSNE: [(&str, &str); 4] = [
    ("hue +0.5", "random conv"),
    ("brightness 0.5", "random conv"),
    ("60 blue boxes", "cutout-color"),
    ("60 random objects", "cutout-color"),
];

#[derive(Serialize, Default)]
struct EncoderResult {
    path: String,
    /// Detection metrics per condition, all tracks together.
    detection: BTreeMap<String, DetectionMetrics>,
    /// Detection metrics per track and condition.
    detection_per_track: BTreeMap<String, BTreeMap<String, DetectionMetrics>>,
    /// Detection metrics per condition and gate size ([`SIZE_BANDS`], all
    /// tracks together), as COCO's AP by object size, and the gates of
    /// 8 px and more matched at [`LOOSE_IOU`] ([`LOOSE_BAND`]) and scored
    /// where wholly visible ([`VISIBLE_BAND`]).
    detection_by_size: BTreeMap<String, BTreeMap<String, DetectionMetrics>>,
    /// Per distractor condition, gates of 8 px and more detected with each
    /// view standardised by its clean view's mean and deviation instead of
    /// its own ([`standardised_with`]): what the input normalisation alone
    /// costs among the distractors.
    detection_clean_statistics: BTreeMap<String, DetectionMetrics>,
    /// Mean cos(clean, disturbed) along the lap, per disturbance (mean over tracks).
    alignment: BTreeMap<String, f64>,
    /// Per track.
    alignment_per_track: BTreeMap<String, BTreeMap<String, f64>>,
    /// Mean cos between frames ≥ 0.5 s apart (mean over tracks).
    different_poses: f64,
    /// Per disturbance: mean ‖z_clean − z_disturbed‖ over mean ‖z_t − z_t'‖
    /// for frames ≥ 0.5 s apart (mean over tracks): below 1, the disturbance
    /// moves the embedding less than a change of pose does.
    relative_shift: BTreeMap<String, f64>,
    /// R² of a ridge-regression probe from z to the centre of the largest
    /// visible gate's box in the image (in [−1, 1]) (fit on half the clean held-out
    /// views, scored on the other half; mean of x and y): how much of the
    /// gate's position a linear read-out of the embedding recovers.
    gate_center_probe_r2: f64,
    /// Mean cos(clean, augmented view), per augmentation (mean over tracks).
    augmentation: BTreeMap<String, f64>,
}

#[derive(Serialize)]
struct Report {
    command: String,
    git_revision: String,
    seed: u64,
    images_per_track: usize,
    lap_frames: BTreeMap<String, usize>,
    sources: Vec<String>,
    encoders: BTreeMap<String, EncoderResult>,
}

fn settings(c: &Condition) -> RenderSettings {
    RenderSettings {
        brightness: c.brightness,
        hue_shift: c.hue,
    }
}

fn scene_for(track: &Track, c: &Condition, seed: u64) -> gate_render::Scene {
    track.scene().with_distractors(&DistractorConfig {
        blue_boxes: c.blue_boxes,
        random_objects: c.objects,
        seed,
    })
}

/// Cosine similarity of paired rows (embeddings need not be normalised).
fn cos_rows(a: &[f32], b: &[f32], d: usize) -> Vec<f64> {
    let dot = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| (p * q) as f64).sum::<f64>();
    a.chunks(d)
        .zip(b.chunks(d))
        .map(|(x, y)| dot(x, y) / (dot(x, x) * dot(y, y)).sqrt().max(1e-12))
        .collect()
}

fn dist_rows(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| ((p - q) as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// R² of ridge regression (with bias) from rows of `z` to `y`, fit on even
/// blocks of 25 rows and scored on odd ones (mean over the two outputs); α
/// is chosen from 1e-4…1 on a held-back third of the training blocks.
fn probe_r2(z: &[f32], y: &[[f64; 2]], d: usize) -> f64 {
    use nalgebra::{DMatrix, DVector};
    let n = y.len();
    if n < 30 {
        return f64::NAN;
    }
    let row = |i: usize, c: usize| if c < d { z[i * d + c] as f64 } else { 1.0 };
    let fit = |rows: &[usize], alpha: f64| -> Option<[DVector<f64>; 2]> {
        let x = DMatrix::from_fn(rows.len(), d + 1, |r, c| row(rows[r], c));
        let mut xtx = x.transpose() * &x;
        for k in 0..d {
            xtx[(k, k)] += alpha;
        }
        let chol = xtx.cholesky()?;
        let w = |out: usize| {
            let yv = DVector::from_iterator(rows.len(), rows.iter().map(|&i| y[i][out]));
            chol.solve(&(x.transpose() * yv))
        };
        Some([w(0), w(1)])
    };
    let score = |w: &[DVector<f64>; 2], rows: &[usize]| -> f64 {
        let mut r2 = 0.0;
        for out in 0..2 {
            let pred: Vec<f64> = rows
                .iter()
                .map(|&i| (0..=d).map(|c| row(i, c) * w[out][c]).sum())
                .collect();
            let truth: Vec<f64> = rows.iter().map(|&i| y[i][out]).collect();
            let m = truth.iter().sum::<f64>() / truth.len() as f64;
            let ss_res: f64 = pred.iter().zip(&truth).map(|(p, t)| (p - t).powi(2)).sum();
            let ss_tot: f64 = truth.iter().map(|t| (t - m).powi(2)).sum();
            r2 += 0.5 * (1.0 - ss_res / ss_tot.max(1e-12));
        }
        r2
    };
    // Blocks of 25 consecutive views (neighbouring frames of a flight go
    // to the same side): even blocks train, odd blocks test; within the
    // training blocks every third block validates α.
    let block = |i: usize| i / 25;
    let (train, test): (Vec<usize>, Vec<usize>) = (0..n).partition(|&i| block(i) % 2 == 0);
    let (inner, val): (Vec<usize>, Vec<usize>) =
        train.iter().partition(|&&i| (block(i) / 2) % 3 != 0);
    let mut best = (f64::NEG_INFINITY, 1e-2);
    for alpha in [1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0] {
        if let Some(w) = fit(&inner, alpha) {
            let s = score(&w, &val);
            if s > best.0 {
                best = (s, alpha);
            }
        }
    }
    fit(&train, best.1).map_or(f64::NAN, |w| score(&w, &test))
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn augmented(images: &ImageBatch, cfg: &AugmentConfig, seed: u64) -> Result<ImageBatch> {
    let x: Vec<f32> = images.data.iter().map(|&b| b as f32 / 255.0).collect();
    let v = augment_batch(&x, images.n, images.height, images.width, cfg, seed);
    let bytes = v
        .iter()
        .map(|f| (f * 255.0).round().clamp(0.0, 255.0) as u8)
        .collect();
    Ok(ImageBatch::from_raw(
        images.n,
        images.height,
        images.width,
        bytes,
    )?)
}

/// A deterministic 2-D t-SNE map of the rows of `z` (`d` floats each).
fn tsne(z: &[f32], d: usize, seed: u64) -> Result<Vec<(f64, f64)>> {
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let rows: Vec<&[f32]> = z.chunks(d).collect();
    let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
    let normal = rand_distr::Normal::new(0.0f32, 1e-4).unwrap_or_else(|_| unreachable!("σ > 0"));
    let init: Vec<f32> = (0..rows.len() * 2)
        .map(|_| normal.sample(&mut rng))
        .collect();
    // bhtsne sums its gradients in rayon's parallel iterators, whose
    // rounding follows the work-stealing: on a one-thread pool the map is
    // the same on every run.
    let run = || {
        bhtsne::tSNE::<f32, &[f32], 2>::new(&rows)
            .perplexity(20.0)
            .epochs(1000)
            .initial_embedding(init)
            .barnes_hut(0.5, |a, b| {
                a.iter()
                    .zip(b.iter())
                    .map(|(p, q)| (p - q).powi(2))
                    .sum::<f32>()
                    .sqrt()
            })
            .embedding()
    };
    let y = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .context("a one-thread pool for the t-SNE")?
        .install(run);
    Ok(y.chunks(2).map(|p| (p[0] as f64, p[1] as f64)).collect())
}

/// The report's settings (the `encoder_report` example's flags).
#[derive(Clone, Debug, clap::Args)]
pub struct ReportArgs {
    /// The encoder (a registered name or a checkpoint path).
    #[arg(long, default_value = "encoder")]
    pub encoder: String,
    /// The encoder it is compared with (default: the detection-only ablation).
    #[arg(long, default_value = "encoder-nobyol")]
    pub ablation: String,
    /// Fresh viewpoints rendered per track and condition.
    #[arg(long, default_value_t = 600)]
    pub images_per_track: usize,
    /// Seed of the viewpoints (not one the dataset used).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Labels of the two encoders (encoder, ablation).
    #[arg(long, value_delimiter = ',', default_value = "byol,detection-only")]
    pub names: Vec<String>,
    /// Prefix of the files written (`<out>.json`, `<out>-detection.png`, …).
    #[arg(long, default_value = "results/encoder")]
    pub out: String,
    /// The teacher flying each track's viewpoints, as `track=model`; a track not listed is flown by the baseline controller.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "circle=teacher-circle,figure8=teacher-figure8,splits=teacher-splits"
    )]
    pub flight_teachers: Vec<String>,
    /// Read both encoders' embeddings out with this pooling (`mean` or
    /// `gated`) instead of the one their checkpoints record; detection is
    /// unchanged.
    #[arg(long)]
    pub pooling: Option<byol_encoder::Pooling>,
}

/// Renders the viewpoints, evaluates both encoders and writes the report.
pub fn run(args: &ReportArgs, registry: &crate::registry::Registry) -> Result<()> {
    let out = args.out.clone();
    let names = args.names.clone();
    if names.len() != 2 || names.iter().any(|n| n.is_empty()) {
        anyhow::bail!(
            "--names takes two non-empty labels separated by a comma (encoder, ablation), got {names:?}"
        );
    }
    let enc_path = registry.resolve(&args.encoder).display().to_string();
    let abl_path = registry.resolve(&args.ablation).display().to_string();
    let per_track = args.images_per_track;
    let seed = args.seed;
    let flight_teacher = |track: &str| {
        args.flight_teachers
            .iter()
            .filter_map(|t| t.split_once('='))
            .find(|(a, _)| *a == track)
            .map(|(_, b)| registry.resolve(b))
    };
    let mut encoders: Vec<(String, String, Encoder)> = vec![(
        names[0].clone(),
        enc_path.clone(),
        Encoder::load(&enc_path).with_context(|| {
            format!(
                "loading {enc_path} (train it with `cargo run --release --example train_encoder`)"
            )
        })?,
    )];
    match Encoder::load(&abl_path) {
        Ok(e) => encoders.push((names[1].clone(), abl_path.clone(), e)),
        Err(e) => println!("no ablation encoder ({e}); reporting the BYOL encoder only"),
    }
    if let Some(p) = args.pooling {
        encoders = encoders
            .into_iter()
            .map(|(n, path, e)| (n, path, e.with_pooling(p)))
            .collect();
    }
    let det = DetectionConfig::default();
    let d = encoders[0].2.config().embedding_dim();
    // One renderer per image size the encoders read (each encoder sees the
    // same viewpoints at its own resolution).
    let mut renderers: Vec<Renderer> = Vec::new();
    let mut renderer_of = Vec::with_capacity(encoders.len());
    for (_, _, e) in &encoders {
        let camera = gate_render::CameraConfig::square(e.config().image_size as u32);
        let k = match renderers.iter().position(|r| r.camera() == &camera) {
            Some(k) => k,
            None => {
                renderers.push(Renderer::new(RendererConfig {
                    camera,
                    ..Default::default()
                })?);
                renderers.len() - 1
            }
        };
        renderer_of.push(k);
    }
    let tracks = ["circle", "figure8", "splits"];
    let mut acc: Vec<Vec<MetricsAccumulator>> = encoders
        .iter()
        .map(|_| {
            CONDITIONS
                .iter()
                .map(|_| MetricsAccumulator::new(det))
                .collect()
        })
        .collect();
    // [encoder][condition][size band]
    let mut size_acc: Vec<Vec<Vec<MetricsAccumulator>>> = encoders
        .iter()
        .map(|(_, _, e)| {
            // Band limits are pixels of a 64 × 64 image: the same gates
            // fall in a band whatever the encoder's resolution.
            let px = e.config().image_size as f32 / 64.0;
            CONDITIONS
                .iter()
                .map(|_| {
                    let loose = DetectionConfig {
                        match_iou: LOOSE_IOU,
                        ..det
                    };
                    SIZE_BANDS
                        .iter()
                        .map(|&(_, lo, hi)| MetricsAccumulator::for_sizes(det, lo * px, hi * px))
                        .chain([
                            MetricsAccumulator::for_sizes(loose, 8.0 * px, f32::INFINITY),
                            MetricsAccumulator::for_sizes(det, 8.0 * px, f32::INFINITY)
                                .with_min_visible(1.0),
                        ])
                        .collect()
                })
                .collect()
        })
        .collect();
    let mut results: Vec<EncoderResult> = encoders
        .iter()
        .map(|(_, p, _)| EncoderResult {
            path: p.clone(),
            ..Default::default()
        })
        .collect();
    let mut diff_per_track: Vec<Vec<f64>> = vec![Vec::new(); encoders.len()];
    let mut aug_acc: Vec<BTreeMap<String, Vec<f64>>> = vec![BTreeMap::new(); encoders.len()];
    let mut align_acc: Vec<BTreeMap<String, Vec<f64>>> = vec![BTreeMap::new(); encoders.len()];
    let mut shift_acc: Vec<BTreeMap<String, Vec<f64>>> = vec![BTreeMap::new(); encoders.len()];
    let mut tsne_panels = Vec::new();
    let mut probe: Vec<(Vec<f32>, Vec<[f64; 2]>)> = vec![(Vec::new(), Vec::new()); encoders.len()];
    let mut lap_frames = BTreeMap::new();
    let mut sources = Vec::new();
    // The views figure: [track][condition column][row] tiles of the first
    // encoder.
    let mut view_tiles: Vec<Vec<Vec<ViewTile>>> = Vec::new();
    // [encoder][condition]: gates ≥ 8 px with the clean view's statistics.
    let mut clean_stats_acc: Vec<Vec<MetricsAccumulator>> = encoders
        .iter()
        .map(|(_, _, e)| {
            let px = e.config().image_size as f32 / 64.0;
            CONDITIONS
                .iter()
                .map(|_| MetricsAccumulator::for_sizes(det, 8.0 * px, f32::INFINITY))
                .collect()
        })
        .collect();
    // The clean views of the current track, per renderer.
    let mut clean_views: Vec<ImageBatch> = Vec::new();
    let bar = ProgressBar::new((tracks.len() * CONDITIONS.len()) as u64);
    for (ti, name) in tracks.iter().enumerate() {
        let track = Track::load(name)?;
        let teacher = flight_teacher(name);
        // Held-out viewpoints: noisy teacher flights with a fresh seed.
        let mut sampler = PoseSampler::new(
            &track,
            teacher.as_deref(),
            16,
            seed * 1000 + ti as u64,
            0.5,
            &[0.0, 0.15, 0.3],
        )?;
        sources.push(format!("{name}: {}", sampler.source));
        let mut poses: Vec<Pose> = Vec::with_capacity(per_track);
        let mut k = 0usize;
        while poses.len() < per_track {
            sampler.step()?;
            k += 1;
            if k.is_multiple_of(5) {
                poses.extend(sampler.poses());
            }
        }
        poses.truncate(per_track);
        let dt = sampler.env().config().dt_s;
        let mut lap = lap_poses(&track, teacher.as_deref(), 3000)?;
        let stride = lap.len().div_ceil(200).max(1);
        lap = lap.into_iter().step_by(stride).collect();
        lap_frames.insert(name.to_string(), lap.len());
        let apart = ((0.5 / dt) as usize).div_ceil(stride).max(1);
        let mut lap_z: Vec<BTreeMap<&str, Vec<f32>>> = vec![BTreeMap::new(); encoders.len()];
        let mut shown: Vec<usize> = Vec::new();
        view_tiles.push((0..VIEW_CONDITIONS.len()).map(|_| Vec::new()).collect());
        for (ci, c) in CONDITIONS.iter().enumerate() {
            let scene = scene_for(&track, c, seed + ti as u64);
            let mut views = Vec::with_capacity(renderers.len());
            for renderer in &mut renderers {
                renderer.set_scene(&scene)?;
                let imgs = renderer.render(&poses, &settings(c))?;
                let truth: Vec<_> = poses
                    .iter()
                    .map(|p| scene.ground_truth(renderer.camera(), p))
                    .collect();
                let lap_imgs = renderer.render(&lap, &settings(c))?;
                views.push((imgs, truth, lap_imgs));
            }
            if ci == 0 {
                clean_views = views.iter().map(|v| v.0.clone()).collect();
            }
            for (ei, (_, _, enc)) in encoders.iter().enumerate() {
                let (imgs, truth, lap_imgs) = &views[renderer_of[ei]];
                let mut track_acc = MetricsAccumulator::new(det);
                for start in (0..imgs.n).step_by(256) {
                    let n = (imgs.n - start).min(256);
                    let chunk = ImageBatch::from_raw(
                        n,
                        imgs.height,
                        imgs.width,
                        imgs.data[start * imgs.image_len()..(start + n) * imgs.image_len()]
                            .to_vec(),
                    )?;
                    let dets = decode(&enc.heads(&chunk)?, 0.01, &det)?;
                    if ei == 0 {
                        let px = enc.config().image_size as f32 / 64.0;
                        if ci == 0 {
                            for k in 0..n {
                                let big = truth[start + k].iter().any(|g| {
                                    det.role(g) == byol_encoder::GateRole::Positive
                                        && byol_encoder::gate_size_px(g) >= 8.0 * px
                                });
                                if big && shown.len() < VIEW_ROWS_PER_TRACK {
                                    shown.push(start + k);
                                }
                            }
                        }
                        if let Some(col) = VIEW_CONDITIONS.iter().position(|v| *v == c.name) {
                            for &i in shown.iter().filter(|&&i| (start..start + n).contains(&i)) {
                                view_tiles[ti][col].push(ViewTile {
                                    rgb: imgs.view(i).to_vec(),
                                    gates: truth[i]
                                        .iter()
                                        .filter(|g| det.role(g) == byol_encoder::GateRole::Positive)
                                        .map(|g| g.bbox_px)
                                        .collect(),
                                    detections: dets[i - start]
                                        .iter()
                                        .filter(|d| d.score >= det.conf_threshold)
                                        .map(|d| d.bbox_px)
                                        .collect(),
                                });
                            }
                        }
                    }
                    for (k, dd) in dets.iter().enumerate() {
                        acc[ei][ci].add(dd, &truth[start + k]);
                        for band in &mut size_acc[ei][ci] {
                            band.add(dd, &truth[start + k]);
                        }
                        track_acc.add(dd, &truth[start + k]);
                    }
                }
                if c.blue_boxes > 0 || c.objects > 0 {
                    let stats = &clean_views[renderer_of[ei]];
                    for start in (0..imgs.n).step_by(256) {
                        let n = (imgs.n - start).min(256);
                        let y = standardised_with(imgs, stats, start, n, enc.device())?;
                        let dets = decode(&enc.net().forward_standardised(&y)?, 0.01, &det)?;
                        for (k, dd) in dets.iter().enumerate() {
                            clean_stats_acc[ei][ci].add(dd, &truth[start + k]);
                        }
                    }
                }
                results[ei]
                    .detection_per_track
                    .entry(name.to_string())
                    .or_default()
                    .insert(c.name.to_string(), track_acc.finish());
                lap_z[ei].insert(c.name, enc.embed_vec(lap_imgs)?);
                if ci == 0 {
                    // Linear-probe data: z of each clean view with a gate,
                    // and the centre of its largest positive gate.
                    let z = enc.embed_vec(imgs)?;
                    for (k, t) in truth.iter().enumerate() {
                        let best = t
                            .iter()
                            .filter(|g| det.role(g) == byol_encoder::GateRole::Positive)
                            .max_by(|a, b| {
                                let area = |g: &&gate_render::GateTruth| {
                                    (g.bbox_px[2] - g.bbox_px[0]) * (g.bbox_px[3] - g.bbox_px[1])
                                };
                                area(a).total_cmp(&area(b))
                            });
                        if let Some(g) = best {
                            probe[ei].0.extend_from_slice(&z[k * d..(k + 1) * d]);
                            probe[ei].1.push([
                                ((g.bbox_px[0] + g.bbox_px[2]) / imgs.width as f32 - 1.0) as f64,
                                ((g.bbox_px[1] + g.bbox_px[3]) / imgs.height as f32 - 1.0) as f64,
                            ]);
                        }
                    }
                    for (aname, acfg) in [
                        (
                            "random conv",
                            AugmentConfig {
                                random_conv_prob: 1.0,
                                cutout_prob: 0.0,
                                ..Default::default()
                            },
                        ),
                        (
                            "cutout-color",
                            AugmentConfig {
                                random_conv_prob: 0.0,
                                cutout_prob: 1.0,
                                ..Default::default()
                            },
                        ),
                    ] {
                        let z = enc.embed_vec(&augmented(lap_imgs, &acfg, seed + 17)?)?;
                        let sims = cos_rows(&lap_z[ei]["clean"], &z, d);
                        aug_acc[ei]
                            .entry(aname.to_string())
                            .or_default()
                            .push(mean(&sims));
                        lap_z[ei].insert(aname, z);
                    }
                }
            }
            bar.inc(1);
        }
        for (ei, (label, _, _)) in encoders.iter().enumerate() {
            let clean = &lap_z[ei]["clean"];
            let n = clean.len() / d;
            let mut sims = Vec::new();
            let mut dists = Vec::new();
            for a in 0..n {
                for b in a + apart..n {
                    let (za, zb) = (&clean[a * d..(a + 1) * d], &clean[b * d..(b + 1) * d]);
                    sims.push(za.iter().zip(zb).map(|(p, q)| (p * q) as f64).sum());
                    dists.push(dist_rows(za, zb));
                }
            }
            let pose_dist = mean(&dists);
            for c in CONDITIONS.iter().skip(1) {
                let z = &lap_z[ei][c.name];
                let m = mean(&cos_rows(clean, z, d));
                align_acc[ei].entry(c.name.to_string()).or_default().push(m);
                let shift: Vec<f64> = clean
                    .chunks(d)
                    .zip(z.chunks(d))
                    .map(|(p, q)| dist_rows(p, q))
                    .collect();
                shift_acc[ei]
                    .entry(c.name.to_string())
                    .or_default()
                    .push(mean(&shift) / pose_dist);
                results[ei]
                    .alignment_per_track
                    .entry(name.to_string())
                    .or_default()
                    .insert(c.name.to_string(), m);
            }
            diff_per_track[ei].push(mean(&sims));
            if ei == 0 {
                for (dist, aug) in TSNE {
                    let mut z = lap_z[ei][aug].clone();
                    z.extend_from_slice(&lap_z[ei][dist]);
                    let pts = tsne(&z, d, seed)?;
                    let (a, b) = pts.split_at(n);
                    tsne_panels.push(Panel {
                        title: format!("{name}: {dist} vs {aug} ({label})"),
                        series: vec![
                            Series::new(format!("augmentation: {aug}"), a.to_vec()),
                            Series::new(format!("test: {dist}"), b.to_vec()),
                        ],
                        ..Default::default()
                    });
                }
            }
        }
    }
    bar.finish();
    for (ei, r) in results.iter_mut().enumerate() {
        for (ci, c) in CONDITIONS.iter().enumerate() {
            r.detection.insert(c.name.to_string(), acc[ei][ci].finish());
            r.detection_by_size.insert(
                c.name.to_string(),
                band_names()
                    .zip(&size_acc[ei][ci])
                    .map(|(band, a)| (band.to_string(), a.finish()))
                    .collect(),
            );
            if c.blue_boxes > 0 || c.objects > 0 {
                r.detection_clean_statistics
                    .insert(c.name.to_string(), clean_stats_acc[ei][ci].finish());
            }
        }
        for (k, v) in &align_acc[ei] {
            r.alignment.insert(k.clone(), mean(v));
        }
        for (k, v) in &shift_acc[ei] {
            r.relative_shift.insert(k.clone(), mean(v));
        }
        for (k, v) in &aug_acc[ei] {
            r.augmentation.insert(k.clone(), mean(v));
        }
        r.different_poses = mean(&diff_per_track[ei]);
        r.gate_center_probe_r2 = probe_r2(&probe[ei].0, &probe[ei].1, d);
    }

    // Print and plot.
    println!(
        "| condition | {} |",
        encoders
            .iter()
            .map(|e| format!("{} AP50 / P / R", e.0))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("|---|{}", "---|".repeat(encoders.len()));
    for c in &CONDITIONS {
        let cells: Vec<String> = results
            .iter()
            .map(|r| {
                let m = &r.detection[c.name];
                format!("{:.3} / {:.3} / {:.3}", m.ap50, m.precision, m.recall)
            })
            .collect();
        println!("| {} | {} |", c.name, cells.join(" | "));
    }
    for (e, r) in encoders.iter().zip(&results) {
        println!(
            "\n| {}: AP50 by gate size (gates) | {} |",
            e.0,
            band_names().collect::<Vec<_>>().join(" | ")
        );
        println!("|---|{}", "---|".repeat(band_names().count()));
        for c in &CONDITIONS {
            let cells: Vec<String> = band_names()
                .map(|b| {
                    let m = &r.detection_by_size[c.name][b];
                    format!("{:.3} ({})", m.ap50, m.gates)
                })
                .collect();
            println!("| {} | {} |", c.name, cells.join(" | "));
        }
    }
    // A table's header: its title, then one column per encoder.
    let header = |title: &str| {
        let names: Vec<&str> = encoders.iter().map(|e| e.0.as_str()).collect();
        println!("\n| {title} | {} |", names.join(" | "));
        println!("|---|{}", "---|".repeat(names.len()));
    };
    header("AP50, gates ≥ 8 px: own statistics / the clean view's");
    for c in CONDITIONS
        .iter()
        .filter(|c| c.blue_boxes > 0 || c.objects > 0)
    {
        let cells: Vec<String> = results
            .iter()
            .map(|r| {
                format!(
                    "{:.3} / {:.3}",
                    r.detection_by_size[c.name][SIZE_BANDS[3].0].ap50,
                    r.detection_clean_statistics[c.name].ap50
                )
            })
            .collect();
        println!("| {} | {} |", c.name, cells.join(" | "));
    }
    header("embedding cos(clean, ·)");
    for c in CONDITIONS.iter().skip(1) {
        let cells: Vec<String> = results
            .iter()
            .map(|r| {
                format!(
                    "{:.3} (shift {:.2})",
                    r.alignment[c.name], r.relative_shift[c.name]
                )
            })
            .collect();
        println!("| {} | {} |", c.name, cells.join(" | "));
    }
    for a in ["random conv", "cutout-color"] {
        let cells: Vec<String> = results
            .iter()
            .map(|r| format!("{:.3}", r.augmentation[a]))
            .collect();
        println!("| augmentation: {a} | {} |", cells.join(" | "));
    }
    let cells: Vec<String> = results
        .iter()
        .map(|r| format!("{:.3}", r.different_poses))
        .collect();
    println!(
        "| different poses (≥ 0.5 s apart) | {} |",
        cells.join(" | ")
    );
    let cells: Vec<String> = results
        .iter()
        .map(|r| format!("{:.3}", r.gate_center_probe_r2))
        .collect();
    println!(
        "| linear probe R² of the gate centre | {} |",
        cells.join(" | ")
    );

    std::fs::create_dir_all("results")?;
    let cats: Vec<String> = CONDITIONS
        .iter()
        .map(|c| {
            c.name
                .replace(" random objects", " obj")
                .replace(" blue boxes", " blue")
        })
        .collect();
    let ap_series: Vec<(String, Vec<f64>)> = encoders
        .iter()
        .zip(&results)
        .map(|(e, r)| {
            (
                e.0.clone(),
                CONDITIONS
                    .iter()
                    .map(|c| r.detection[c.name].ap50)
                    .collect(),
            )
        })
        .collect();
    bar_groups(
        format!("{out}-detection.png"),
        "gate detection AP50 on held-out views, per condition",
        "AP50",
        &cats,
        &ap_series,
        1100,
        450,
    )?;
    let mut al_cats: Vec<String> = cats[1..].to_vec();
    al_cats.push("diff. poses".into());
    let al_series: Vec<(String, Vec<f64>)> = encoders
        .iter()
        .zip(&results)
        .map(|(e, r)| {
            let mut v: Vec<f64> = CONDITIONS
                .iter()
                .skip(1)
                .map(|c| r.alignment[c.name])
                .collect();
            v.push(r.different_poses);
            (e.0.clone(), v)
        })
        .collect();
    bar_groups(
        format!("{out}-alignment.png"),
        "embedding cosine similarity to the clean frame (last group: between different poses)",
        "cos similarity",
        &al_cats,
        &al_series,
        1100,
        450,
    )?;
    scatter_grid(format!("{out}-tsne.png"), &tsne_panels, 4, 1600, 1200)?;
    // Row-major: each viewpoint's conditions side by side.
    let mut tiles = Vec::new();
    for track in view_tiles {
        let rows = track.iter().map(Vec::len).min().unwrap_or(0);
        let mut cols: Vec<_> = track.into_iter().map(|c| c.into_iter()).collect();
        for _ in 0..rows {
            for col in &mut cols {
                tiles.extend(col.next());
            }
        }
    }
    save_views_png(
        &format!("{out}-views.png"),
        &tiles,
        VIEW_CONDITIONS.len(),
        encoders[0].2.config().image_size,
    )?;
    let report = Report {
        command: command_line(),
        git_revision: git_revision(),
        seed,
        images_per_track: per_track,
        lap_frames,
        sources,
        encoders: encoders.iter().map(|e| e.0.clone()).zip(results).collect(),
    };
    write_json(format!("{out}.json"), &report)?;
    println!(
        "wrote {out}.json, {out}-detection.png, {out}-alignment.png, {out}-tsne.png, {out}-views.png"
    );
    Ok(())
}
