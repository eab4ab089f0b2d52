//! Which of a placement's distractors move a vision student's action.
//!
//! [`crate::sensitivity`] measures how far a whole placement moves the
//! student's action along its clean flight. This module splits that
//! deviation among the placement's distractors: for each one, the mean
//! deviation over the first steps of the flight with *only* that
//! distractor in the room and with *all but* that one, beside where it
//! sits in the start view (the share of the image it changes on its own,
//! and how far from the first gate's opening). The distractors that
//! matter are then taken out of the room and the episodes flown again
//! ([`race_env::evaluate_in_scene`]): if success comes back when the few
//! distractors with the largest effect are gone, and not when as many
//! others are, the placement is lost to those few.
//!
//! [`embedding_effects`] asks the same of the image encoder alone, at the
//! start view: how much closer each distractor's absence brings the
//! embedding to the clean view's, and which detections of the gate
//! detector it alone accounts for — whether the distractors that move the
//! action are the ones that move the encoder.

use anyhow::{Result, bail};
use byol_encoder::{Detection, DetectionConfig, Encoder, decode, iou};
use gate_render::{CameraConfig, ImageBatch, Pose, RenderSettings, Renderer, Scene};
use race_env::{EvalConfig, Policy};
use serde::Serialize;

use crate::sensitivity::{SensitivityEpisode, along_clean_flight_in_scene};

/// One distractor's part in the deviation of the student's action.
#[derive(Clone, Debug, Serialize)]
pub struct DistractorEffect {
    /// Its index in the scene's distractors.
    pub index: usize,
    /// Its shape (`Debug` of its kind: `Box` for a blue box).
    pub kind: String,
    /// Its centre (m).
    pub position_m: [f32; 3],
    /// Its distance from the drone's start position (m).
    pub distance_m: f32,
    /// Share of the start view's pixels it changes on its own (a pixel
    /// counts if a channel moves by more than 8 of 255).
    pub image_share: f64,
    /// The centroid of those pixels (px), if any.
    pub image_centroid_px: Option<[f32; 2]>,
    /// From that centroid to the centre of the first gate's opening in the
    /// start view (px); `None` if the distractor is out of view or the
    /// gate behind the camera.
    pub gate_distance_px: Option<f32>,
    /// Mean deviation over the window with only this distractor.
    pub alone: f32,
    /// Mean deviation over the window with every distractor but this one.
    pub left_out: f32,
}

impl DistractorEffect {
    /// How much the placement's deviation drops without this distractor:
    /// `all − left_out` (the larger, the more it matters among the rest).
    pub fn drop_without(&self, all: f32) -> f32 {
        all - self.left_out
    }
}

/// A placement's deviation split among its distractors.
#[derive(Clone, Debug, Serialize)]
pub struct Attribution {
    /// Steps from the start the deviations are averaged over.
    pub window_steps: usize,
    /// Mean deviation over the window with every distractor.
    pub all: f32,
    /// One entry per distractor, in the scene's order.
    pub effects: Vec<DistractorEffect>,
}

impl Attribution {
    /// Distractor indices, largest [`DistractorEffect::drop_without`]
    /// first (ties by index).
    pub fn by_drop(&self) -> Vec<usize> {
        self.ranked(|e| e.drop_without(self.all))
    }

    /// Distractor indices, largest deviation alone first (ties by index).
    pub fn by_alone(&self) -> Vec<usize> {
        self.ranked(|e| e.alone)
    }

    fn ranked(&self, key: impl Fn(&DistractorEffect) -> f32) -> Vec<usize> {
        let mut order: Vec<&DistractorEffect> = self.effects.iter().collect();
        order.sort_by(|a, b| key(b).total_cmp(&key(a)).then(a.index.cmp(&b.index)));
        order.iter().map(|e| e.index).collect()
    }
}

/// `scene` with the distractors at `indices` kept (`keep = true`) or taken
/// out (`keep = false`), in their order; an index out of range is an
/// error.
pub fn with_distractors_at(scene: &Scene, indices: &[usize], keep: bool) -> Result<Scene> {
    if let Some(&bad) = indices.iter().find(|&&i| i >= scene.distractors.len()) {
        bail!(
            "distractor {bad} does not exist: the scene has {}",
            scene.distractors.len()
        );
    }
    let mut out = scene.clone();
    out.distractors = scene
        .distractors
        .iter()
        .enumerate()
        .filter(|(i, _)| indices.contains(i) == keep)
        .map(|(_, d)| *d)
        .collect();
    Ok(out)
}

/// The mean deviation over the first `window` steps of the episodes.
fn window_mean(episodes: &[SensitivityEpisode], window: usize) -> f32 {
    let (sum, n) = episodes
        .iter()
        .flat_map(|e| e.steps.iter().take(window))
        .fold((0.0f64, 0usize), |(s, n), st| {
            (s + st.deviation as f64, n + 1)
        });
    if n == 0 { 0.0 } else { (sum / n as f64) as f32 }
}

/// Pixels of `a` that differ from `b` (a channel by more than 8): their
/// share of the image and their centroid.
fn changed_pixels(a: &[u8], b: &[u8], width: usize) -> (f64, Option<[f32; 2]>) {
    let (mut n, mut sx, mut sy) = (0usize, 0.0f64, 0.0f64);
    for (k, (p, q)) in a.chunks_exact(3).zip(b.chunks_exact(3)).enumerate() {
        if p.iter().zip(q).any(|(x, y)| x.abs_diff(*y) > 8) {
            n += 1;
            sx += (k % width) as f64 + 0.5;
            sy += (k / width) as f64 + 0.5;
        }
    }
    let total = a.len() / 3;
    let centroid = (n > 0).then(|| [(sx / n as f64) as f32, (sy / n as f64) as f32]);
    (n as f64 / total.max(1) as f64, centroid)
}

/// Splits the deviation that `scene`'s distractors cause in `student`'s
/// action over the first `window` steps of its clean flights (`eval`'s
/// episodes; `shadow` a second copy of the student, `teacher` its
/// teacher, as in [`crate::sensitivity::along_clean_flight`]) among the
/// distractors one by one: one flight with all of them, then per
/// distractor one with it alone and one without it. `start` is the pose
/// the start view is rendered from (the first episode's). `scene` must be
/// the track's with distractors; both renderers must render `camera`.
#[allow(clippy::too_many_arguments)]
pub fn attribute(
    student: &mut dyn Policy,
    shadow: &mut dyn Policy,
    teacher: &mut dyn Policy,
    eval: &EvalConfig,
    scene: &Scene,
    camera: &CameraConfig,
    start: &Pose,
    clean_renderer: &mut Renderer,
    disturbed_renderer: &mut Renderer,
    window: usize,
) -> Result<Attribution> {
    if window == 0 {
        bail!("the window needs at least one step");
    }
    if scene.distractors.is_empty() {
        bail!("the scene has no distractors to attribute the deviation to");
    }
    let settings = RenderSettings::default();
    let mut run = |s: &Scene,
                   student: &mut dyn Policy,
                   shadow: &mut dyn Policy,
                   teacher: &mut dyn Policy,
                   disturbed_renderer: &mut Renderer|
     -> Result<f32> {
        let eps = along_clean_flight_in_scene(
            student,
            shadow,
            teacher,
            eval,
            &eval.render,
            s,
            clean_renderer,
            disturbed_renderer,
            window,
        )?;
        Ok(window_mean(&eps, window))
    };
    let all = run(scene, student, shadow, teacher, disturbed_renderer)?;
    // The start view, clean, and the first gate's opening centre in it.
    let clean_scene = with_distractors_at(scene, &[], true)?;
    disturbed_renderer.set_scene(&clean_scene)?;
    let clean_view = disturbed_renderer.render(std::slice::from_ref(start), &settings)?;
    let truth = clean_scene.ground_truth(camera, start);
    let gate_centre = truth.first().filter(|t| t.corners_in_front).map(|t| {
        let c = t.corners_px.iter().fold(glam::Vec2::ZERO, |a, &p| a + p) / 4.0;
        [c.x, c.y]
    });
    let start_pos = start.position;
    let mut effects = Vec::with_capacity(scene.distractors.len());
    for (j, d) in scene.distractors.iter().enumerate() {
        let alone_scene = with_distractors_at(scene, &[j], true)?;
        disturbed_renderer.set_scene(&alone_scene)?;
        let view = disturbed_renderer.render(std::slice::from_ref(start), &settings)?;
        let (image_share, image_centroid_px) =
            changed_pixels(&view.data, &clean_view.data, view.width);
        let gate_distance_px = match (image_centroid_px, gate_centre) {
            (Some(c), Some(g)) => Some(((c[0] - g[0]).powi(2) + (c[1] - g[1]).powi(2)).sqrt()),
            _ => None,
        };
        let alone = run(&alone_scene, student, shadow, teacher, disturbed_renderer)?;
        let left_out = run(
            &with_distractors_at(scene, &[j], false)?,
            student,
            shadow,
            teacher,
            disturbed_renderer,
        )?;
        let p = d.pose.position;
        effects.push(DistractorEffect {
            index: j,
            kind: format!("{:?}", d.kind),
            position_m: p.to_array(),
            distance_m: (p - start_pos).length(),
            image_share,
            image_centroid_px,
            gate_distance_px,
            alone,
            left_out,
        });
    }
    Ok(Attribution {
        window_steps: window,
        all,
        effects,
    })
}

/// One distractor's part in what the placement does to the encoder at
/// the start view ([`embedding_effects`]).
#[derive(Clone, Debug, Serialize)]
pub struct EmbeddingEffect {
    /// Its index in the scene's distractors.
    pub index: usize,
    /// How much closer the embedding of the start view comes to the clean
    /// view's without it: `|z_all − z_clean| − |z_without − z_clean|`.
    pub drop: f32,
    /// Detections of the whole placement's start view (score at least the
    /// threshold) that the view without it does not have (none of its
    /// detections overlaps them at IoU ≥ 0.5): what it alone makes the
    /// detector see.
    pub added_detections: usize,
}

/// What a placement's distractors do to the encoder at the start view.
#[derive(Clone, Debug, Serialize)]
pub struct EmbeddingAttribution {
    /// Score threshold of the detections counted.
    pub min_score: f32,
    /// `|z_all − z_clean|`: how far the whole placement moves the
    /// embedding (unit-norm embeddings, so at most 2).
    pub all: f32,
    /// Detections of the clean start view.
    pub detections_clean: usize,
    /// Detections of the whole placement's start view.
    pub detections_all: usize,
    /// `|z_all − z_clean|` with the placement's start view standardised by
    /// the clean view's mean and standard deviation instead of its own
    /// (the encoder's first step): how much of the change comes through
    /// the per-image statistics alone.
    pub all_clean_stats: f32,
    /// Detections of the placement's start view standardised that way.
    pub detections_all_clean_stats: usize,
    /// One per distractor, in scene order.
    pub effects: Vec<EmbeddingEffect>,
}

impl EmbeddingAttribution {
    /// Distractor indices by decreasing [`EmbeddingEffect::drop`].
    pub fn by_drop(&self) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..self.effects.len()).collect();
        idx.sort_by(|&a, &b| self.effects[b].drop.total_cmp(&self.effects[a].drop));
        idx
    }
}

/// Euclidean distance of two embeddings.
fn l2(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f32>()
        .sqrt()
}

/// Detections of `a` that no detection of `b` overlaps at IoU ≥ 0.5.
fn unmatched(a: &[Detection], b: &[Detection]) -> usize {
    a.iter()
        .filter(|d| b.iter().all(|e| iou(&d.bbox_px, &e.bbox_px) < 0.5))
        .count()
}

/// Splits what `scene`'s distractors do to `encoder` at the start view
/// (rendered from `start` by `renderer`, at the encoder's input size)
/// among them: the start view is rendered clean, with every distractor,
/// and with every distractor but each one in turn; per distractor, how
/// much closer its absence brings the embedding to the clean view's, and
/// how many detections of score ≥ `min_score` (non-maximum suppression as
/// `det` says) it alone accounts for. Leaves `renderer` on `scene`.
pub fn embedding_effects(
    encoder: &Encoder,
    scene: &Scene,
    start: &Pose,
    renderer: &mut Renderer,
    min_score: f32,
    det: &DetectionConfig,
) -> Result<EmbeddingAttribution> {
    if scene.distractors.is_empty() {
        bail!("the scene has no distractors to attribute the embedding's change to");
    }
    if !(0.0..=1.0).contains(&min_score) {
        bail!("min_score must be a score in [0, 1], got {min_score}");
    }
    let settings = RenderSettings::default();
    let mut scenes = vec![with_distractors_at(scene, &[], true)?, scene.clone()];
    for j in 0..scene.distractors.len() {
        scenes.push(with_distractors_at(scene, &[j], false)?);
    }
    let mut data = Vec::new();
    let (mut h, mut w) = (0, 0);
    for s in &scenes {
        renderer.set_scene(s)?;
        let view = renderer.render(std::slice::from_ref(start), &settings)?;
        (h, w) = (view.height, view.width);
        data.extend(view.data);
    }
    renderer.set_scene(scene)?;
    let views = ImageBatch::from_raw(scenes.len(), h, w, data)?;
    let z = encoder.embed_vec(&views)?;
    let d = z.len() / scenes.len();
    let dist = |a: usize, b: usize| l2(&z[a * d..(a + 1) * d], &z[b * d..(b + 1) * d]);
    let dets = decode(&encoder.heads(&views)?, min_score, det)?;
    let all = dist(1, 0);
    // The placed view standardised with the clean view's statistics.
    let px = |i: usize| -> Vec<f32> {
        views.data[i * h * w * 3..(i + 1) * h * w * 3]
            .iter()
            .map(|&b| b as f32 / 255.0)
            .collect()
    };
    let (clean_px, placed_px) = (px(0), px(1));
    let mean = clean_px.iter().sum::<f32>() / clean_px.len() as f32;
    let var = clean_px.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / clean_px.len() as f32;
    // As `GateEncoder::standardise`: the same 1e-4 under the root.
    let std = (var + 1e-4).sqrt();
    // Both views through the same path (the graph), so that equal inputs
    // give equal embeddings.
    let y: Vec<f32> = clean_px
        .iter()
        .chain(&placed_px)
        .map(|v| (v - mean) / std)
        .collect();
    let y = candle_core::Tensor::from_vec(y, (2, h, w, 3), encoder.device())?;
    let heads = encoder.net().forward_standardised(&y)?;
    let z_cs = encoder
        .net()
        .embedding(&heads)?
        .flatten_all()?
        .to_vec1::<f32>()?;
    let all_clean_stats = l2(&z_cs[..d], &z_cs[d..]);
    let detections_all_clean_stats = decode(&heads, min_score, det)?[1].len();
    let effects = (0..scene.distractors.len())
        .map(|j| EmbeddingEffect {
            index: j,
            drop: all - dist(2 + j, 0),
            added_detections: unmatched(&dets[1], &dets[2 + j]),
        })
        .collect();
    Ok(EmbeddingAttribution {
        min_score,
        all,
        detections_clean: dets[0].len(),
        detections_all: dets[1].len(),
        all_clean_stats,
        detections_all_clean_stats,
        effects,
    })
}

/// Which distractors a removal flight takes out of the room.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RemovalRule {
    /// The `k` with the largest [`DistractorEffect::drop_without`].
    LargestDrop,
    /// The `k` with the largest deviation alone.
    LargestAlone,
    /// `k` drawn uniformly at random (the control).
    Random,
}

/// The placement's episodes flown with some distractors taken out.
#[derive(Clone, Debug, Serialize)]
pub struct RemovalFlight {
    /// How the distractors taken out were chosen.
    pub rule: RemovalRule,
    /// The draw (0 but for [`RemovalRule::Random`]).
    pub draw: usize,
    /// The distractors taken out (indices in the scene).
    pub removed: Vec<usize>,
    /// Successful episodes.
    pub successes: usize,
    /// Episodes flown.
    pub episodes: usize,
}

/// Flies `eval`'s episodes of `policy` in `scene` with, for each `k` of
/// `ks`, the `k` distractors of largest drop and of largest deviation
/// alone taken out (by `attribution`), and `random_draws` times `k` others
/// drawn at random (seeded by `seed`, `k` and the draw); the first flight
/// (`k = 0`, rule [`RemovalRule::Random`], draw 0) is the whole placement.
/// `renderer` must render the env's camera.
#[allow(clippy::too_many_arguments)]
pub fn removal_flights(
    policy: &mut dyn Policy,
    eval: &EvalConfig,
    scene: &Scene,
    attribution: &Attribution,
    ks: &[usize],
    random_draws: usize,
    seed: u64,
    renderer: &mut Renderer,
) -> Result<Vec<RemovalFlight>> {
    use rand::SeedableRng;
    let n = scene.distractors.len();
    if attribution.effects.len() != n {
        bail!(
            "the attribution has {} distractors, the scene {n}",
            attribution.effects.len()
        );
    }
    if let Some(&k) = ks.iter().find(|&&k| k > n) {
        bail!("cannot take out {k} distractors: the scene has {n}");
    }
    let mut fly = |rule, draw, removed: Vec<usize>| -> Result<RemovalFlight> {
        let s = with_distractors_at(scene, &removed, false)?;
        let r = race_env::evaluate_in_scene(policy, eval, renderer, &s)?;
        Ok(RemovalFlight {
            rule,
            draw,
            removed,
            successes: r.successes,
            episodes: r.episodes,
        })
    };
    let mut out = vec![fly(RemovalRule::Random, 0, Vec::new())?];
    let (by_drop, by_alone) = (attribution.by_drop(), attribution.by_alone());
    for &k in ks.iter().filter(|&&k| k > 0) {
        out.push(fly(RemovalRule::LargestDrop, 0, by_drop[..k].to_vec())?);
        out.push(fly(RemovalRule::LargestAlone, 0, by_alone[..k].to_vec())?);
        for d in 0..random_draws {
            let mut rng = rand::rngs::SmallRng::seed_from_u64(
                seed ^ ((k as u64) << 32) ^ (d as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15),
            );
            let mut pick = rand::seq::index::sample(&mut rng, n, k).into_vec();
            pick.sort_unstable();
            out.push(fly(RemovalRule::Random, d, pick)?);
        }
    }
    Ok(out)
}

/// Removal flights of one count and rule pooled over placements.
#[derive(Clone, Debug, Serialize)]
pub struct PooledRemoval {
    /// Distractors taken out per flight.
    pub removed: usize,
    /// How they were chosen (the whole placement: `removed` 0).
    pub rule: RemovalRule,
    /// Successful episodes over every placement and draw.
    pub successes: usize,
    /// Episodes over every placement and draw.
    pub episodes: usize,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// 95 % Wilson interval, episodes taken as independent (the random
    /// draws of one placement are not, so it is too narrow for them).
    pub ci95_low: f64,
    /// Upper end of that interval.
    pub ci95_high: f64,
    /// Success rate per placement (over its draws), in placement order.
    pub per_placement: Vec<f64>,
}

/// Pools the removal flights of several placements (one
/// [`removal_flights`] result each, same counts and draws) by count and
/// rule, in the order of the first placement's flights.
pub fn pool(placements: &[Vec<RemovalFlight>]) -> Vec<PooledRemoval> {
    let mut out: Vec<PooledRemoval> = Vec::new();
    for (p, flights) in placements.iter().enumerate() {
        for f in flights {
            let key = (f.removed.len(), f.rule);
            let row = match out.iter().position(|r| (r.removed, r.rule) == key) {
                Some(i) => &mut out[i],
                None => {
                    out.push(PooledRemoval {
                        removed: key.0,
                        rule: key.1,
                        successes: 0,
                        episodes: 0,
                        success_rate: 0.0,
                        ci95_low: 0.0,
                        ci95_high: 0.0,
                        per_placement: Vec::new(),
                    });
                    out.last_mut().expect("just pushed")
                }
            };
            row.successes += f.successes;
            row.episodes += f.episodes;
            // Per placement: successes and episodes, divided at the end.
            if row.per_placement.len() <= 2 * p + 1 {
                row.per_placement.resize(2 * (p + 1), 0.0);
            }
            row.per_placement[2 * p] += f.successes as f64;
            row.per_placement[2 * p + 1] += f.episodes as f64;
        }
    }
    for r in &mut out {
        r.success_rate = r.successes as f64 / r.episodes.max(1) as f64;
        (r.ci95_low, r.ci95_high) = race_env::wilson_interval(r.successes, r.episodes, 1.96);
        r.per_placement = r
            .per_placement
            .chunks_exact(2)
            .map(|c| if c[1] > 0.0 { c[0] / c[1] } else { f64::NAN })
            .collect();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensitivity::tests::student;
    use gate_render::{DistractorConfig, RendererConfig};
    use policy_tcn::{MlpActorCritic, MlpConfig};
    use race_env::{RaceVecEnv, Track};

    #[test]
    fn keeping_and_taking_out_distractors() {
        let scene = Track::circle().scene().with_distractors(&DistractorConfig {
            blue_boxes: 5,
            random_objects: 0,
            seed: 1,
        });
        let kept = with_distractors_at(&scene, &[1, 3], true).unwrap();
        assert_eq!(
            kept.distractors,
            vec![scene.distractors[1], scene.distractors[3]]
        );
        let out = with_distractors_at(&scene, &[1, 3], false).unwrap();
        assert_eq!(
            out.distractors,
            vec![
                scene.distractors[0],
                scene.distractors[2],
                scene.distractors[4]
            ]
        );
        assert_eq!(out.gates, scene.gates);
        let err = with_distractors_at(&scene, &[5], false).unwrap_err();
        assert!(err.to_string().contains("distractor 5"), "{err}");
    }

    /// The first episode's start pose of `eval` and the circle scene with
    /// two boxes: one behind the camera (index 0) and one a few metres
    /// ahead of it (index 1).
    fn behind_and_ahead(eval: &EvalConfig) -> (Pose, Scene) {
        let env = RaceVecEnv::new(eval.env.clone(), 1, eval.seed).unwrap();
        let start = env.body_poses()[0];
        let template = Track::circle().scene().with_distractors(&DistractorConfig {
            blue_boxes: 1,
            random_objects: 0,
            seed: 0,
        });
        let forward = start.rotation * glam::Vec3::X;
        let mut ahead = template.distractors[0];
        ahead.pose.position = start.position + 2.5 * forward;
        let mut behind = ahead;
        behind.pose.position = start.position - 4.0 * forward;
        let mut scene = Track::circle().scene();
        scene.distractors = vec![behind, ahead];
        (start, scene)
    }

    /// A box in view moves the action alone and its absence lowers the
    /// deviation; one behind the camera does neither; the rankings follow.
    #[test]
    fn a_box_in_view_matters_and_one_behind_the_camera_does_not() {
        let mut eval = EvalConfig::for_track(Track::circle());
        eval.episodes = 2;
        let camera = eval.env.camera;
        let (start, scene) = behind_and_ahead(&eval);
        let (mut s, mut sh) = (student(), student());
        let mut teacher = MlpActorCritic::new(MlpConfig::default()).unwrap();
        let mut r1 = Renderer::new(RendererConfig::default()).unwrap();
        let mut r2 = Renderer::new(RendererConfig::default()).unwrap();
        let a = attribute(
            &mut s,
            &mut sh,
            &mut teacher,
            &eval,
            &scene,
            &camera,
            &start,
            &mut r1,
            &mut r2,
            3,
        )
        .unwrap();
        assert_eq!(a.effects.len(), 2);
        let (b, f) = (&a.effects[0], &a.effects[1]);
        assert!(
            f.image_share > 0.05,
            "the box ahead fills {}",
            f.image_share
        );
        assert_eq!(b.image_share, 0.0);
        assert!(b.image_centroid_px.is_none() && b.gate_distance_px.is_none());
        assert!(a.all > 0.0);
        assert!(f.alone > 0.0 && b.alone == 0.0, "{} {}", f.alone, b.alone);
        // Without the box ahead, only the one behind is left: no deviation.
        assert_eq!(f.left_out, 0.0);
        assert_eq!(b.left_out, a.all);
        assert_eq!(a.by_drop(), vec![1, 0]);
        assert_eq!(a.by_alone(), vec![1, 0]);
    }

    /// The encoder's side: a box filling the view moves the embedding and
    /// one behind the camera does not; the views are rendered at the
    /// encoder's input size.
    #[test]
    fn the_embedding_moves_with_a_box_in_view_only() {
        let eval = EvalConfig::for_track(Track::circle());
        let camera = eval.env.camera;
        let (start, scene) = behind_and_ahead(&eval);
        let encoder = Encoder::new(byol_encoder::EncoderConfig::default(), 0).unwrap();
        let mut r = Renderer::new(RendererConfig {
            camera,
            ..Default::default()
        })
        .unwrap();
        let det = DetectionConfig::default();
        let a = embedding_effects(&encoder, &scene, &start, &mut r, 0.5, &det).unwrap();
        assert_eq!(a.effects.len(), 2);
        assert!(a.all > 0.0, "the placement moves z by {}", a.all);
        // Without the box behind, the view is the whole placement's; without
        // the box ahead, it is the clean one.
        assert_eq!(a.effects[0].drop, 0.0);
        assert_eq!(a.effects[0].added_detections, 0);
        assert!(
            (a.effects[1].drop - a.all).abs() < 1e-6,
            "{:?}",
            a.effects[1]
        );
        assert_eq!(a.by_drop(), vec![1, 0]);
        // With only the box behind the camera the placed view is the clean
        // one, and so are its statistics: nothing moves.
        let mut behind_only = scene.clone();
        behind_only.distractors = vec![scene.distractors[0]];
        let b = embedding_effects(&encoder, &behind_only, &start, &mut r, 0.5, &det).unwrap();
        assert_eq!(b.all, 0.0);
        assert_eq!(b.all_clean_stats, 0.0);
        assert_eq!(b.detections_all_clean_stats, b.detections_clean);
        let e = embedding_effects(&encoder, &scene, &start, &mut r, 1.5, &det).unwrap_err();
        assert!(e.to_string().contains("min_score"), "{e}");
        let e = embedding_effects(
            &encoder,
            &Track::circle().scene(),
            &start,
            &mut r,
            0.5,
            &det,
        )
        .unwrap_err();
        assert!(e.to_string().contains("no distractors"), "{e}");
    }

    /// The removal flights take out what their rule says, the random draws
    /// repeat with the seed, and asking for more than the scene holds is
    /// an error.
    #[test]
    fn removal_flights_take_out_what_their_rule_says() {
        let mut eval = EvalConfig::for_track(Track::circle());
        eval.episodes = 1;
        eval.env.max_episode_s = 0.1;
        let scene = Track::circle().scene().with_distractors(&DistractorConfig {
            blue_boxes: 6,
            random_objects: 0,
            seed: 2,
        });
        let effect = |index: usize, alone: f32, left_out: f32| DistractorEffect {
            index,
            kind: "Box".into(),
            position_m: [0.0; 3],
            distance_m: 0.0,
            image_share: 0.0,
            image_centroid_px: None,
            gate_distance_px: None,
            alone,
            left_out,
        };
        let attribution = Attribution {
            window_steps: 1,
            all: 1.0,
            effects: (0..6)
                .map(|i| effect(i, i as f32, 0.5 + 0.1 * i as f32))
                .collect(),
        };
        assert_eq!(attribution.by_drop(), vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(attribution.by_alone(), vec![5, 4, 3, 2, 1, 0]);
        let mut s = student();
        let mut r = Renderer::new(RendererConfig::default()).unwrap();
        let flights =
            removal_flights(&mut s, &eval, &scene, &attribution, &[2], 2, 9, &mut r).unwrap();
        assert_eq!(flights.len(), 1 + 2 + 2);
        assert!(flights[0].removed.is_empty());
        assert_eq!(flights[1].rule, RemovalRule::LargestDrop);
        assert_eq!(flights[1].removed, vec![0, 1]);
        assert_eq!(flights[2].removed, vec![5, 4]);
        for f in &flights[3..] {
            assert_eq!(f.rule, RemovalRule::Random);
            assert_eq!(f.removed.len(), 2);
            assert!(f.removed[0] < f.removed[1] && f.removed[1] < 6);
            assert_eq!(f.episodes, 1);
        }
        let again =
            removal_flights(&mut s, &eval, &scene, &attribution, &[2], 2, 9, &mut r).unwrap();
        assert_eq!(again[3].removed, flights[3].removed);
        assert_eq!(again[4].removed, flights[4].removed);
        let err =
            removal_flights(&mut s, &eval, &scene, &attribution, &[7], 1, 9, &mut r).unwrap_err();
        assert!(err.to_string().contains("cannot take out 7"), "{err}");
    }

    #[test]
    fn pooling_sums_counts_and_rules_over_placements() {
        let f = |rule, removed: usize, successes| RemovalFlight {
            rule,
            draw: 0,
            removed: (0..removed).collect(),
            successes,
            episodes: 10,
        };
        let a = vec![
            f(RemovalRule::Random, 0, 0),
            f(RemovalRule::LargestDrop, 3, 10),
            f(RemovalRule::Random, 3, 2),
            f(RemovalRule::Random, 3, 4),
        ];
        let b = vec![
            f(RemovalRule::Random, 0, 6),
            f(RemovalRule::LargestDrop, 3, 8),
            f(RemovalRule::Random, 3, 6),
            f(RemovalRule::Random, 3, 0),
        ];
        let p = pool(&[a, b]);
        assert_eq!(p.len(), 3);
        assert_eq!((p[0].removed, p[0].successes, p[0].episodes), (0, 6, 20));
        assert_eq!(p[0].per_placement, vec![0.0, 0.6]);
        assert_eq!((p[1].rule, p[1].successes), (RemovalRule::LargestDrop, 18));
        assert_eq!((p[2].successes, p[2].episodes), (12, 40));
        assert_eq!(p[2].per_placement, vec![0.3, 0.3]);
        assert!((p[2].success_rate - 0.3).abs() < 1e-12);
        assert!(p[2].ci95_low < 0.3 && p[2].ci95_high > 0.3);
    }
}
