//! What limits the vision student: how well the TCN can imitate the teacher
//! from different inputs, on held-out teacher flight.
//!
//! Records two sets of teacher flight (training and held-out, different
//! seeds; half the episodes start along the track) with the camera
//! rendered every step, and fits one TCN student (the default
//! architecture, `L_A + 0.1·L_E`) per input variant on the first set:
//!
//! - `vision`: `[z_t, s̄_t]`, the student's real input;
//! - `state-only`: `[s̄_t]` alone (no image);
//! - `privileged`: `[g_t, s̄_t]` with `g_t` the teacher's own gate
//!   observation (next gate's and following gate's corners in the body
//!   frame, 24 floats) in place of the image.
//!
//! The held-out action error L_A of each tells apart what the image
//! embedding contributes (vision vs state-only) from what imitation can
//! reach with perfect gate information (privileged). Writes
//! `results/student_probe-<track>.json`. About 6 minutes on this machine.

use crate::manifest::{command_line, git_revision, write_json};
use anyhow::{Context, Result};
use byol_encoder::Encoder;
use candle_core::Tensor;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use gate_render::{ImageBatch, RenderSettings, Renderer, RendererConfig};
use policy_tcn::{MlpActorCritic, TcnConfig, TcnStudent, imitation_loss};
use race_env::{
    ACTION_DIM, EnvConfig, RaceVecEnv, STUDENT_STATE_DIM, StepBuffers, TEACHER_OBS_DIM, Track,
    VecEnv,
};
use rand::SeedableRng;
use rand::rngs::SmallRng;
use rand::seq::SliceRandom;
use serde::Serialize;

/// Teacher-flown steps with every input variant's features.
#[derive(Default)]
struct Recording {
    z: Vec<f32>,
    state: Vec<f32>,
    gates: Vec<f32>,
    actions: Vec<f32>,
    latents: Vec<f32>,
    /// Previous step of the same episode (usize::MAX: none).
    prev: Vec<usize>,
}

const GATE_DIM: usize = 24;

#[allow(clippy::too_many_arguments)]
fn record(
    track: &Track,
    teacher: &MlpActorCritic,
    encoder: &Encoder,
    renderer: &mut Renderer,
    envs: usize,
    steps: usize,
    seed: u64,
) -> Result<Recording> {
    let mut cfg = EnvConfig::for_track(track.clone());
    cfg.camera = *renderer.camera();
    cfg.init.along_track_prob = 0.5;
    let mut env = RaceVecEnv::new(cfg, envs, seed)?;
    renderer.set_scene(&track.scene())?;
    let mut obs = vec![0f32; envs * TEACHER_OBS_DIM];
    env.reset(&mut obs)?;
    let mut buf = StepBuffers::new(envs, TEACHER_OBS_DIM);
    let mut state = vec![0f32; envs * STUDENT_STATE_DIM];
    let mut images = ImageBatch::default();
    let mut last = vec![usize::MAX; envs];
    let mut rec = Recording::default();
    let d = encoder.config().embedding_dim();
    for _ in 0..steps {
        let (ta, tl) = teacher.labels(&obs)?;
        env.write_student_state(&mut state)?;
        renderer.render_into(&env.body_poses(), &RenderSettings::default(), &mut images)?;
        let z = encoder.embed_vec(&images)?;
        for i in 0..envs {
            let o = &obs[i * TEACHER_OBS_DIM..(i + 1) * TEACHER_OBS_DIM];
            rec.z.extend_from_slice(&z[i * d..(i + 1) * d]);
            rec.state
                .extend_from_slice(&state[i * STUDENT_STATE_DIM..(i + 1) * STUDENT_STATE_DIM]);
            rec.gates.extend_from_slice(&o[15..39]);
            rec.prev.push(last[i]);
            last[i] = rec.prev.len() - 1;
        }
        rec.actions.extend_from_slice(&ta);
        rec.latents.extend_from_slice(&tl);
        env.step(&ta, &mut buf)?;
        obs.copy_from_slice(&buf.obs);
        for i in 0..envs {
            if buf.terminated[i] || buf.truncated[i] {
                last[i] = usize::MAX;
            }
        }
    }
    Ok(rec)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
enum Variant {
    Vision,
    StateOnly,
    Privileged,
}

impl Variant {
    fn extra_dim(self, d: usize) -> usize {
        match self {
            Variant::Vision => d,
            Variant::StateOnly => 0,
            Variant::Privileged => GATE_DIM,
        }
    }

    fn features(self, rec: &Recording, d: usize) -> Vec<f32> {
        let n = rec.prev.len();
        let e = self.extra_dim(d);
        let mut f = Vec::with_capacity(n * (e + STUDENT_STATE_DIM));
        for i in 0..n {
            match self {
                Variant::Vision => f.extend_from_slice(&rec.z[i * d..(i + 1) * d]),
                Variant::StateOnly => {}
                Variant::Privileged => {
                    f.extend_from_slice(&rec.gates[i * GATE_DIM..(i + 1) * GATE_DIM])
                }
            }
            f.extend_from_slice(&rec.state[i * STUDENT_STATE_DIM..(i + 1) * STUDENT_STATE_DIM]);
        }
        f
    }
}

/// Windows of `h` steps ending at each of `idx`, zero-padded before the
/// episode start.
fn windows(feats: &[f32], prev: &[usize], idx: &[usize], h: usize, c: usize) -> Vec<f32> {
    let mut out = vec![0f32; idx.len() * h * c];
    for (k, &i) in idx.iter().enumerate() {
        let w = &mut out[k * h * c..(k + 1) * h * c];
        let mut j = i;
        for t in (0..h).rev() {
            w[t * c..(t + 1) * c].copy_from_slice(&feats[j * c..(j + 1) * c]);
            j = prev[j];
            if j == usize::MAX {
                break;
            }
        }
    }
    out
}

fn rows(v: &[f32], idx: &[usize], w: usize) -> Vec<f32> {
    idx.iter()
        .flat_map(|&i| v[i * w..(i + 1) * w].iter().copied())
        .collect()
}

#[derive(Serialize)]
struct VariantResult {
    variant: Variant,
    input_dim: usize,
    train_action_loss: f32,
    heldout_action_loss: f32,
    heldout_latent_loss: f32,
    fit_s: f64,
}

#[derive(Serialize)]
struct Report {
    command: String,
    git_revision: String,
    track: String,
    encoder: String,
    train_steps: usize,
    heldout_steps: usize,
    updates: usize,
    /// Variance of the teacher's (clamped) actions on the held-out set,
    /// the action loss of a constant predictor.
    heldout_action_variance: f32,
    results: Vec<VariantResult>,
}

#[allow(clippy::too_many_arguments)]
fn loss_on(
    tcn: &TcnStudent,
    feats: &[f32],
    rec: &Recording,
    idx: &[usize],
    h: usize,
    c: usize,
    l: usize,
) -> Result<(f32, f32)> {
    let (mut sa, mut se) = (0f64, 0f64);
    for chunk in idx.chunks(512) {
        let x = tcn.normalized_windows(&windows(feats, &rec.prev, chunk, h, c))?;
        let out = tcn.forward(&x)?;
        let dev = tcn.device();
        let ya = Tensor::from_vec(rows(&rec.actions, chunk, ACTION_DIM), (chunk.len(), 4), dev)?;
        let yl = Tensor::from_vec(rows(&rec.latents, chunk, l), (chunk.len(), l), dev)?;
        let (_, la, le) = imitation_loss(&out, &ya, &yl, 0.1)?;
        sa += la.to_scalar::<f32>()? as f64 * chunk.len() as f64;
        se += le.to_scalar::<f32>()? as f64 * chunk.len() as f64;
    }
    let n = idx.len().max(1) as f64;
    Ok(((sa / n) as f32, (se / n) as f32))
}

/// The probe's settings (the `student_probe` example's flags).
#[derive(Clone, Debug, clap::Args)]
pub struct ProbeArgs {
    /// Track: a built-in name or a TOML file.
    #[arg(long, default_value = "circle")]
    pub track: String,
    /// Parallel envs of the recorded flights.
    #[arg(long, default_value_t = 32)]
    pub envs: usize,
    /// Control steps of the training recording (the held-out one is half).
    #[arg(long, default_value_t = 300)]
    pub steps: usize,
    /// Gradient updates per fitted student.
    #[arg(long, default_value_t = 800)]
    pub updates: usize,
    /// The encoder (a registered name or a checkpoint path).
    #[arg(long, default_value = "encoder")]
    pub encoder: String,
    /// Seed of the recordings and the fits.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Only these variants (comma-separated: vision, state-only, privileged).
    #[arg(long, value_delimiter = ',')]
    pub variants: Option<Vec<String>>,
    /// The TCN's smallest input standard deviation for normalisation.
    #[arg(long, default_value_t = TcnConfig::default().min_input_std)]
    pub min_std: f64,
}

/// Records the teacher's flight, fits one student per variant and writes
/// `results/student_probe-<track>.json`.
pub fn run(args: &ProbeArgs, registry: &crate::registry::Registry) -> Result<()> {
    let only = args.variants.clone();
    let min_std = args.min_std;
    let track = Track::load(&args.track)?;
    let (envs, steps, updates, seed) = (args.envs, args.steps, args.updates, args.seed);
    let enc_path = registry.resolve(&args.encoder).display().to_string();
    let teacher_path = crate::models::shipped_teacher_path(registry, &track.name)
        .with_context(|| format!("no teacher registered for `{}`", track.name))?;
    let teacher = crate::models::load_teacher(&teacher_path)?;
    let encoder = Encoder::load(&enc_path).with_context(|| format!("loading {enc_path}"))?;
    let mut renderer = Renderer::new(RendererConfig {
        camera: gate_render::CameraConfig::square(encoder.config().image_size as u32),
        ..Default::default()
    })?;
    let d = encoder.config().embedding_dim();
    let train = record(&track, &teacher, &encoder, &mut renderer, envs, steps, seed)?;
    let test = record(
        &track,
        &teacher,
        &encoder,
        &mut renderer,
        envs,
        steps / 2,
        seed + 7919,
    )?;
    let test_idx: Vec<usize> = (0..test.prev.len()).collect();
    let mean: Vec<f64> = (0..ACTION_DIM)
        .map(|k| {
            test.actions
                .iter()
                .skip(k)
                .step_by(4)
                .map(|v| *v as f64)
                .sum::<f64>()
        })
        .map(|s| s / test.prev.len() as f64)
        .collect();
    let var = test
        .actions
        .iter()
        .enumerate()
        .map(|(i, v)| (*v as f64 - mean[i % 4]).powi(2))
        .sum::<f64>()
        / test.actions.len() as f64;
    println!(
        "{}: {} training and {} held-out teacher steps; held-out action variance {var:.4}",
        track.name,
        train.prev.len(),
        test.prev.len()
    );
    let mut results = Vec::new();
    for variant in [Variant::Vision, Variant::StateOnly, Variant::Privileged] {
        let name = serde_json::to_value(variant)?
            .as_str()
            .unwrap_or_default()
            .to_string();
        if only.as_ref().is_some_and(|o| !o.contains(&name)) {
            continue;
        }
        let t0 = std::time::Instant::now();
        let cfg = TcnConfig {
            embedding_dim: variant.extra_dim(d),
            latent_dim: teacher.latent_dim(),
            min_input_std: min_std,
            ..Default::default()
        };
        let (h, c, l) = (cfg.history, cfg.input_dim(), cfg.latent_dim);
        let mut tcn = TcnStudent::new(cfg, seed)?;
        let f_train = variant.features(&train, d);
        let f_test = variant.features(&test, d);
        tcn.norm.update(&f_train);
        let mut opt = AdamW::new(
            tcn.vars(),
            ParamsAdamW {
                lr: 1e-3,
                weight_decay: 1e-4,
                ..Default::default()
            },
        )?;
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut idx: Vec<usize> = (0..train.prev.len()).collect();
        idx.shuffle(&mut rng);
        let mut pos = 0;
        for _ in 0..updates {
            if pos + 256 > idx.len() {
                idx.shuffle(&mut rng);
                pos = 0;
            }
            let chunk = &idx[pos..pos + 256];
            pos += 256;
            let x = tcn.normalized_windows(&windows(&f_train, &train.prev, chunk, h, c))?;
            let out = tcn.forward(&x)?;
            let dev = tcn.device().clone();
            let ya = Tensor::from_vec(rows(&train.actions, chunk, 4), (256, 4), &dev)?;
            let yl = Tensor::from_vec(rows(&train.latents, chunk, l), (256, l), &dev)?;
            let (loss, _, _) = imitation_loss(&out, &ya, &yl, 0.1)?;
            opt.backward_step(&loss)?;
        }
        let all: Vec<usize> = (0..train.prev.len()).collect();
        let (tr, _) = loss_on(&tcn, &f_train, &train, &all, h, c, l)?;
        let (la, le) = loss_on(&tcn, &f_test, &test, &test_idx, h, c, l)?;
        let r = VariantResult {
            variant,
            input_dim: c,
            train_action_loss: tr,
            heldout_action_loss: la,
            heldout_latent_loss: le,
            fit_s: t0.elapsed().as_secs_f64(),
        };
        println!(
            "{:?}: input {c}/step, L_A train {tr:.4}, held-out {la:.4} (L_E {le:.3}), {:.0} s",
            variant, r.fit_s
        );
        results.push(r);
    }
    std::fs::create_dir_all("results")?;
    let path = format!("results/student_probe-{}.json", track.name);
    write_json(
        &path,
        &Report {
            command: command_line(),
            git_revision: git_revision(),
            track: track.name.clone(),
            encoder: enc_path,
            train_steps: train.prev.len(),
            heldout_steps: test.prev.len(),
            updates,
            heldout_action_variance: var as f32,
            results,
        },
    )?;
    println!("wrote {path}");
    Ok(())
}
