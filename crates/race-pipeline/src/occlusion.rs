//! What a distractor placement does to the view of the track, measured
//! along a state-based policy's flight: how often the distractors hide the
//! next gate, for how long at a stretch, and whether the line runs through
//! them.
//!
//! The distractors of the evaluation (`gate_render::Scene::with_distractors`)
//! are visual only: the env does not collide with them, and a placement
//! can put a gate-sized blue slab between the drone and the next gate, or
//! across the racing line, where the camera flies through it. Such a
//! placement tests occlusion, not distraction. [`occlusion_along_flight`]
//! flies a policy that needs no images (the teacher; its student flies the
//! same line within centimetres) through an evaluation config and, at every
//! control step, compares the next gate's ground truth
//! (`gate_render::Scene::ground_truth`) in the scene with and without the
//! distractors: the gate counts as *hidden* when it is in the image and
//! unoccluded without them and more than half of its in-image frame is
//! behind them. `cargo run --release --example distractor_occlusion`
//! joins it with the per-placement success of a student's tables.

use anyhow::{Result, bail};
use gate_render::Pose;
use gate_render::scene::Distractor;
use race_env::glam::Vec3;
use race_env::{ClosedLoop, EvalConfig, Policy, RaceVecEnv};
use serde::{Deserialize, Serialize};

/// How a distractor placement covers the next gate along one flight.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlacementOcclusion {
    /// The distractor placement seed.
    pub seed: u64,
    /// Control steps flown (all episodes).
    pub steps: usize,
    /// Share of the steps with the next gate in the image (no distractors).
    pub next_gate_in_view: f64,
    /// Share of the steps with the next gate hidden by the distractors (in
    /// the image and unoccluded without them, occluded with them).
    pub hidden: f64,
    /// Longest stretch of consecutive hidden steps in one episode (s).
    pub longest_hidden_s: f64,
    /// Share of the steps with the camera inside a distractor's box.
    pub camera_inside: f64,
    /// Closest approach of the body centre to a distractor's box surface
    /// over the flight (m; negative inside it).
    pub min_clearance_m: f64,
    /// Distractors whose box the body centre passed within 0.5 m of.
    pub near_line: usize,
}

/// Signed distance from `p` to the surface of the box `pose`, `half`
/// (negative inside).
fn box_distance(pose: &Pose, half: Vec3, p: Vec3) -> f32 {
    let q = pose.inverse_transform_point(p).abs() - half;
    q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
}

fn distractor_distance(d: &Distractor, p: Vec3) -> f32 {
    box_distance(&d.pose, d.half_extents, p)
}

/// Flies `policy` (it must not need images) through `cfg` — the
/// evaluation protocol's starts, `cfg.episodes` envs from `cfg.seed` — and
/// measures how the distractors of `cfg.distractors` cover the next gate.
pub fn occlusion_along_flight(
    policy: &mut dyn Policy,
    cfg: &EvalConfig,
) -> Result<PlacementOcclusion> {
    if policy.needs_images() {
        bail!(
            "{} needs images; fly a state-based policy (the teacher) to measure occlusion",
            policy.name()
        );
    }
    if cfg.episodes == 0 {
        bail!("episodes must be at least 1");
    }
    cfg.distractors.validate()?;
    let clean = cfg.env.track.scene();
    let cluttered = clean.clone().with_distractors(&cfg.distractors);
    let mut env_cfg = cfg.env.clone();
    // The evaluation protocol's starts (as `race_env::evaluate`).
    env_cfg.init.along_track_prob = 0.0;
    env_cfg.init.after_gate_prob = 0.0;
    let camera = env_cfg.camera;
    let dt = env_cfg.dt_s;
    let n = cfg.episodes;
    let mut env = RaceVecEnv::new(env_cfg, n, cfg.seed)?;
    for i in 0..n {
        policy.reset(i);
    }
    let mut done = vec![false; n];
    let mut run = vec![0usize; n];
    let mut out = PlacementOcclusion {
        seed: cfg.distractors.seed,
        min_clearance_m: f64::INFINITY,
        ..Default::default()
    };
    let (mut in_view, mut hidden, mut inside, mut longest) = (0usize, 0usize, 0usize, 0usize);
    let mut near = vec![false; cluttered.distractors.len()];
    let mut lp = ClosedLoop::new(n);
    while done.iter().any(|d| !d) {
        let poses = env.body_poses();
        for i in (0..n).filter(|&i| !done[i]) {
            let gate = env.target_gate(i);
            let without = clean.ground_truth(&camera, &poses[i])[gate];
            let with = cluttered.ground_truth(&camera, &poses[i])[gate];
            out.steps += 1;
            let seen = without.in_frame && !without.occluded;
            in_view += usize::from(without.in_frame);
            if seen && with.occluded {
                hidden += 1;
                run[i] += 1;
                longest = longest.max(run[i]);
            } else {
                run[i] = 0;
            }
            let eye = camera.camera_pose(&poses[i]).position;
            let body = poses[i].position;
            for (k, d) in cluttered.distractors.iter().enumerate() {
                if distractor_distance(d, eye) < 0.0 {
                    inside += 1;
                }
                let c = distractor_distance(d, body);
                out.min_clearance_m = out.min_clearance_m.min(c as f64);
                near[k] |= c < 0.5;
            }
        }
        let ended = lp.step(&mut env, policy, None, &cfg.render, &done)?;
        for (i, e) in ended.into_iter().enumerate() {
            done[i] |= e.is_some();
        }
    }
    let steps = out.steps.max(1) as f64;
    out.next_gate_in_view = in_view as f64 / steps;
    out.hidden = hidden as f64 / steps;
    out.camera_inside = inside as f64 / steps;
    out.longest_hidden_s = longest as f64 * dt;
    out.near_line = near.iter().filter(|&&b| b).count();
    if cluttered.distractors.is_empty() {
        out.min_clearance_m = f64::INFINITY;
    }
    Ok(out)
}

/// Ranks with ties averaged (1-based).
pub fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        for &k in &idx[i..=j] {
            r[k] = (i + j) as f64 / 2.0 + 1.0;
        }
        i = j + 1;
    }
    r
}

/// Spearman's ρ: Pearson's correlation of the ranks (`None` when either
/// side is constant).
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    let (rx, ry) = (ranks(x), ranks(y));
    let n = rx.len() as f64;
    let (mx, my) = (rx.iter().sum::<f64>() / n, ry.iter().sum::<f64>() / n);
    let cov: f64 = rx.iter().zip(&ry).map(|(a, b)| (a - mx) * (b - my)).sum();
    let vx: f64 = rx.iter().map(|a| (a - mx).powi(2)).sum();
    let vy: f64 = ry.iter().map(|b| (b - my).powi(2)).sum();
    (vx > 0.0 && vy > 0.0).then(|| cov / (vx * vy).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use gate_render::DistractorConfig;
    use race_env::{BaselinePolicy, Track};

    #[test]
    fn box_distance_is_signed() {
        let pose = Pose::new(Vec3::new(1.0, 0.0, 0.0), Default::default());
        let half = Vec3::new(0.5, 0.5, 0.5);
        assert!((box_distance(&pose, half, Vec3::new(3.0, 0.0, 0.0)) - 1.5).abs() < 1e-6);
        assert!((box_distance(&pose, half, Vec3::new(1.0, 0.0, 0.0)) + 0.5).abs() < 1e-6);
        let corner = box_distance(&pose, half, Vec3::new(2.5, 1.5, 0.0));
        assert!((corner - 2f32.sqrt()).abs() < 1e-5);
    }

    #[test]
    fn no_distractors_hide_nothing_and_a_placement_of_many_hides_some() {
        let track = Track::circle();
        let mut cfg = EvalConfig::for_track(track.clone());
        cfg.episodes = 2;
        cfg.env.max_episode_s = 4.0;
        let mut policy =
            BaselinePolicy::new(&track, &cfg.env.airframe, Default::default()).unwrap();
        let none = occlusion_along_flight(&mut policy, &cfg).unwrap();
        assert!(none.steps > 100);
        assert!(none.next_gate_in_view > 0.2, "{none:?}");
        assert_eq!(none.hidden, 0.0);
        assert_eq!(none.camera_inside, 0.0);
        assert_eq!(none.near_line, 0);
        // Many large boxes in a small room: some of them must hide a gate.
        cfg.distractors = DistractorConfig {
            blue_boxes: 400,
            random_objects: 0,
            seed: 3,
        };
        let many = occlusion_along_flight(&mut policy, &cfg).unwrap();
        assert_eq!(
            many.steps, none.steps,
            "the distractors do not change the flight"
        );
        assert!(many.hidden > 0.0, "{many:?}");
        assert!(many.near_line > 0 && many.min_clearance_m < 0.5, "{many:?}");
    }

    #[test]
    fn spearman_of_monotone_and_reversed_and_tied() {
        let x = [0.1, 0.5, 0.2, 0.9];
        assert!((spearman(&x, &[1.0, 3.0, 2.0, 4.0]).unwrap() - 1.0).abs() < 1e-12);
        assert!((spearman(&x, &[4.0, 2.0, 3.0, 1.0]).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(ranks(&[2.0, 1.0, 2.0]), vec![2.5, 1.0, 2.5]);
        assert_eq!(spearman(&x, &[1.0; 4]), None);
    }
}
