//! The encoder's training set: first-person images with ground truth
//! along teacher rollouts (and perturbed ones) on every built-in track,
//! from an [`EncoderRecipe`].
//!
//! Per track (an equal share of `images`): 32 envs fly the recipe's
//! `flight_teachers` (the baseline controller for a track without one)
//! from along-track starts, with Gaussian action noise of a per-episode
//! scale in {0, 0.15, 0.3} so the flights wander off the teacher's line
//! the way a student's will. Every third control step each env's body pose
//! is kept; half of the kept poses are also perturbed (position σ = 0.3 m,
//! roll/pitch σ = 8°, yaw σ = 15°). The clean scene is rendered (no hue,
//! brightness or distractor disturbance: those are the test) and written
//! in shards of 2048 images with their ground truth and a manifest
//! (`byol_encoder::Dataset` reads it).
//!
//! `distractor_prob = P` (0 for the clean dataset) renders each group of
//! 64 images, with probability P, in a scene holding 0..=`max_blue_boxes`
//! blue boxes and 0..=`max_random_objects` random objects at a fresh
//! placement (placement seeds ≥ 2³², never the evaluation's); their ground
//! truth counts gates hidden behind the distractors as occluded. These
//! draws come from their own seeded stream, so P leaves the viewpoints and
//! their perturbations unchanged.
//!
//! `room_color_prob = Q` (default 0) renders each group, with probability
//! Q, with the warehouse's floor, ceiling and walls in colours drawn
//! uniformly from the RGB cube (`gate_render::RoomColors::random`, seeds ≥
//! 2³³), the gates in their blue: domain randomisation of the background.
//! Neither the test's hue shift (which turns every colour, the gates'
//! too) nor any of its distractors; its draws come from a stream of their
//! own, so Q = 0 writes the dataset it always did.

use std::path::Path;

use anyhow::Result;
use byol_encoder::{DatasetManifest, DetectionConfig, GateRole, ShardLabels, ShardWriter};
use gate_render::{
    DistractorConfig, ImageBatch, Pose, RenderSettings, Renderer, RendererConfig, Scene,
};
use glam::{EulerRot, Quat, Vec3};
use indicatif::{ProgressBar, ProgressStyle};
use race_env::Track;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use crate::manifest::{command_line, git_revision};
use crate::recipe::EncoderRecipe;
use crate::registry::Registry;
use crate::rollout::PoseSampler;

const SHARD: usize = 2048;
const ENVS: usize = 32;
/// Images that share one scene choice (clean or one distractor placement).
const GROUP: usize = 64;

/// Renders the dataset of `recipe` into `out` (shards + manifest), and a
/// grid of eight views per track with their ground-truth boxes to
/// `preview_png` when given. Returns the dataset's manifest.
pub fn generate(
    recipe: &EncoderRecipe,
    registry: &Registry,
    out: &Path,
    preview_png: Option<&Path>,
) -> Result<DatasetManifest> {
    let total = recipe.images;
    let seed = recipe.dataset_seed;
    let distractor_prob = recipe.distractor_prob;
    let max_blue_boxes = recipe.max_blue_boxes;
    let max_random_objects = recipe.max_random_objects;
    let mut scene_rng = SmallRng::seed_from_u64(seed ^ 0xd157_7ac7_0125_0bb5);
    let room_color_prob = recipe.room_color_prob.unwrap_or(0.0);
    let mut room_rng = SmallRng::seed_from_u64(seed ^ 0x0c01_0125_0f00_7e55);
    let tracks = ["circle", "figure8", "splits"];
    let mut renderer = Renderer::new(RendererConfig {
        camera: recipe.camera(),
        ..Default::default()
    })?;
    let size = renderer.camera().width as usize;
    let mut sources = Vec::new();
    let mut writer = ShardWriter::new(
        out,
        DatasetManifest {
            image_size: size,
            seed,
            tracks: tracks.iter().map(|s| s.to_string()).collect(),
            command: command_line(),
            git_revision: git_revision(),
            distractor_prob,
            max_blue_boxes,
            max_random_objects,
            room_color_prob,
            ..Default::default()
        },
    )?;
    let bar = ProgressBar::new(total as u64);
    bar.set_style(ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] {pos}/{len} images {msg}",
    )?);
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut preview: Option<ImageBatch> = None;
    let mut preview_count = [0usize; 3];
    let (mut images, mut labels) = (
        Vec::new(),
        ShardLabels {
            image_size: size,
            ..Default::default()
        },
    );
    for (ti, name) in tracks.iter().enumerate() {
        let share = total / tracks.len() + usize::from(ti < total % tracks.len());
        let track = Track::load(name)?;
        let scene = track.scene();
        renderer.set_scene(&scene)?;
        let teacher = recipe.flight_teacher(name).map(|t| registry.resolve(t));
        let mut sampler = PoseSampler::new(
            &track,
            teacher.as_deref(),
            ENVS,
            seed + ti as u64,
            0.5,
            &[0.0, 0.15, 0.3],
        )?;
        // The teacher as the recipe names it (a registered name or a path
        // relative to the repository), not the resolved path of this machine.
        let source = match recipe.flight_teacher(name) {
            Some(t) => format!("{name}: teacher {t}"),
            None => format!("{name}: {}", sampler.source),
        };
        bar.println(&source);
        sources.push(source);
        let mut made = 0;
        let mut step = 0usize;
        let mut pending: Vec<Pose> = Vec::new();
        while made < share {
            sampler.step()?;
            step += 1;
            if !step.is_multiple_of(3) {
                continue;
            }
            for p in sampler.poses() {
                pending.push(p);
                if rng.random::<bool>() {
                    pending.push(perturb(&p, &mut rng));
                }
            }
            if pending.len() >= 256 || made + pending.len() >= share {
                pending.truncate(share - made);
                // Each group of GROUP images: the clean scene or, with
                // probability P, one with a fresh distractor placement.
                let mut batch = ImageBatch::zeros(0, size, size);
                let mut truth = Vec::with_capacity(pending.len());
                for group in pending.chunks(GROUP) {
                    let distract =
                        distractor_prob > 0.0 && scene_rng.random::<f32>() < distractor_prob;
                    let group_scene = if distract {
                        let cfg = DistractorConfig {
                            blue_boxes: scene_rng.random_range(0..=max_blue_boxes),
                            random_objects: scene_rng.random_range(0..=max_random_objects),
                            seed: scene_rng.random::<u32>() as u64 | (1 << 32),
                        };
                        scene.clone().with_distractors(&cfg)
                    } else {
                        scene.clone()
                    };
                    let group_scene = if room_color_prob > 0.0
                        && room_rng.random::<f32>() < room_color_prob
                    {
                        group_scene.with_room_colors(room_rng.random::<u32>() as u64 | (1 << 33))
                    } else {
                        group_scene
                    };
                    set_scene_if_changed(&mut renderer, &group_scene)?;
                    let b = renderer.render(group, &RenderSettings::default())?;
                    batch.data.extend_from_slice(&b.data);
                    batch.n += b.n;
                    truth.extend(
                        group
                            .iter()
                            .map(|p| group_scene.ground_truth(renderer.camera(), p)),
                    );
                }
                images.extend_from_slice(&batch.data);
                // Eight views per track, with their positive gates boxed.
                if preview_count[ti] < 8 {
                    let p = preview.get_or_insert_with(|| ImageBatch::zeros(0, size, size));
                    for k in (0..batch.n)
                        .step_by(batch.n / 8 + 1)
                        .take(8 - preview_count[ti])
                    {
                        let mut img = batch.view(k).to_vec();
                        for g in &truth[k] {
                            if DetectionConfig::default().role(g) == GateRole::Positive {
                                draw_box(&mut img, size, g.bbox_px);
                            }
                        }
                        p.data.extend_from_slice(&img);
                        p.n += 1;
                        preview_count[ti] += 1;
                    }
                }
                for (p, t) in pending.iter().zip(truth) {
                    labels.tracks.push(name.to_string());
                    let (x, y, z, w) = (p.rotation.x, p.rotation.y, p.rotation.z, p.rotation.w);
                    labels
                        .poses
                        .push([p.position.x, p.position.y, p.position.z, x, y, z, w]);
                    labels.truth.push(t);
                }
                made += pending.len();
                bar.inc(pending.len() as u64);
                pending.clear();
                if labels.truth.len() >= SHARD {
                    writer.write(&images, &labels)?;
                    images.clear();
                    labels.tracks.clear();
                    labels.poses.clear();
                    labels.truth.clear();
                }
            }
        }
    }
    if !labels.truth.is_empty() {
        writer.write(&images, &labels)?;
    }
    writer.manifest_mut().source = sources.join("; ");
    if let (Some(p), Some(png)) = (preview.take(), preview_png) {
        if let Some(d) = png.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d)?;
        }
        p.upscaled(3)
            .save_grid_png(&(0..p.n).collect::<Vec<_>>(), 8, png)?;
        println!("wrote {} (ground-truth boxes in red)", png.display());
    }
    let manifest = writer.finish()?;
    bar.finish();
    println!(
        "wrote {} images in {} shards to {} ({:.0} s)",
        manifest.count,
        manifest.shards.len(),
        out.display(),
        bar.elapsed().as_secs_f64()
    );
    Ok(manifest)
}

/// Uploads `scene` unless the renderer already holds it (uploading
/// rebuilds the mesh).
fn set_scene_if_changed(renderer: &mut Renderer, scene: &Scene) -> Result<()> {
    if renderer.scene() != scene {
        renderer.set_scene(scene)?;
    }
    Ok(())
}

/// A pose moved off the flown one: position σ 0.3 m, roll/pitch σ 8°, yaw
/// σ 15°.
fn perturb(p: &Pose, rng: &mut SmallRng) -> Pose {
    let g =
        |rng: &mut SmallRng, s: f32| Normal::new(0.0f32, s).map(|n| n.sample(rng)).unwrap_or(0.0);
    let dp = Vec3::new(g(rng, 0.3), g(rng, 0.3), g(rng, 0.3));
    let dq = Quat::from_euler(
        EulerRot::ZYX,
        g(rng, 15f32.to_radians()),
        g(rng, 8f32.to_radians()),
        g(rng, 8f32.to_radians()),
    );
    Pose::new(p.position + dp, (dq * p.rotation).normalize())
}

/// Draws a red rectangle outline `[x0, y0, x1, y1]` (px) into an RGB image.
fn draw_box(img: &mut [u8], size: usize, b: [f32; 4]) {
    let clamp = |v: f32| (v.max(0.0) as usize).min(size - 1);
    let (x0, y0, x1, y1) = (clamp(b[0]), clamp(b[1]), clamp(b[2]), clamp(b[3]));
    let mut put = |x: usize, y: usize| img[(y * size + x) * 3..][..3].copy_from_slice(&[255, 0, 0]);
    for x in x0..=x1 {
        put(x, y0);
        put(x, y1);
    }
    for y in y0..=y1 {
        put(x0, y);
        put(x1, y);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recipe::{EncoderOverrides, load};

    /// The registry and the shipped `encoder` recipe, cut to `images` images.
    fn shipped_recipe(images: usize) -> (Registry, EncoderRecipe) {
        let r = Registry::shipped().unwrap();
        let entry = r.get("encoder").unwrap();
        let mut recipe: EncoderRecipe =
            load(&r.recipe(entry), &EncoderOverrides::default()).unwrap();
        recipe.images = images;
        (r, recipe)
    }

    /// The manifest names each track's flight teacher as the recipe does
    /// (a registered name), never the path it resolved to on this machine.
    #[test]
    fn the_manifest_records_the_flight_teachers_as_the_recipe_names_them() {
        let (r, recipe) = shipped_recipe(12);
        let dir = std::env::temp_dir().join(format!("vr-dataset-{}", std::process::id()));
        let m = generate(&recipe, &r, &dir, None).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(m.count, 12);
        let expected: Vec<String> = ["circle", "figure8", "splits"]
            .iter()
            .map(|t| match recipe.flight_teacher(t) {
                Some(name) => format!("{t}: teacher {name}"),
                None => format!("{t}: baseline controller"),
            })
            .collect();
        assert_eq!(m.source, expected.join("; "));
        assert!(
            !m.source.contains(r.root().to_str().unwrap()),
            "{}",
            m.source
        );
    }

    /// Random room colours change the images but not the viewpoints or
    /// the gates' ground truth; with the share 0 the dataset is the one
    /// written without the field.
    #[test]
    fn room_colours_change_the_images_but_not_the_viewpoints() {
        let (r, recipe) = shipped_recipe(6);
        let base = std::env::temp_dir().join(format!("vr-room-{}", std::process::id()));
        let read = |q: Option<f32>, name: &str| {
            let mut rc = recipe.clone();
            rc.room_color_prob = q;
            let dir = base.join(name);
            let m = generate(&rc, &r, &dir, None).unwrap();
            let (ds, _) = byol_encoder::Dataset::load(&dir).unwrap();
            (m, ds)
        };
        let (m0, plain) = read(None, "none");
        let (m1, zero) = read(Some(0.0), "zero");
        let (m2, all) = read(Some(1.0), "all");
        std::fs::remove_dir_all(&base).ok();
        assert_eq!((m0.room_color_prob, m2.room_color_prob), (0.0, 1.0));
        assert_eq!(m1.room_color_prob, 0.0);
        assert_eq!(zero.images, plain.images);
        assert_ne!(all.images, plain.images);
        assert_eq!(all.labels.poses, plain.labels.poses);
        for (a, b) in all.labels.truth.iter().zip(&plain.labels.truth) {
            for (ga, gb) in a.iter().zip(b) {
                assert_eq!(ga.bbox_px, gb.bbox_px);
            }
        }
    }
}
