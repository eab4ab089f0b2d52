//! Vision-in-the-loop throughput: render + encode + TCN + physics for a
//! batch of envs, with the time of each stage.
//!
//! `cargo run --release --example vision_throughput [-- --envs 64] [--steps 200]
//! [--encoder NAME|PATH[,NAME|PATH…] | --width W] [--members K]`
//!
//! Uses the shipped encoder (`models/encoder.safetensors`; a fresh one if
//! absent), or the one `--encoder` names, or a fresh encoder of `--width`
//! times the default channels (speed does not depend on the weights), and a
//! default-size TCN student (untrained, for the same reason), on `circle`,
//! and prints env steps per second and the encoder's images per second in
//! the loop; `--members K` times an ensemble of K such students
//! (`policy_tcn::StudentEnsemble`) instead, and several comma-separated
//! `--encoder`s an ensemble whose members read them in turn (member k the
//! encoder k mod E; every encoder embeds each image once). Run it on an
//! otherwise idle machine.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::time::{Duration, Instant};

use anyhow::Result;
use byol_encoder::{Encoder, EncoderConfig};
use clap::Parser;
use gate_render::{ImageBatch, RenderSettings, Renderer, RendererConfig};
use policy_tcn::{StudentEnsemble, TcnConfig, TcnStudent, VisionStudent};
use race_env::{ACTION_DIM, EnvConfig, RaceVecEnv, STUDENT_STATE_DIM, StepBuffers, Track, VecEnv};

/// Measure the vision student's closed-loop throughput.
#[derive(Parser)]
struct Cli {
    /// Parallel envs.
    #[arg(long, default_value_t = 64)]
    envs: usize,
    /// Control steps.
    #[arg(long, default_value_t = 200)]
    steps: usize,
    /// Encoder to time: a registered name or a checkpoint path (default:
    /// the shipped `encoder`); several, comma-separated, for an ensemble
    /// on several encoders.
    #[arg(long, conflicts_with = "width", value_delimiter = ',')]
    encoder: Vec<String>,
    /// Time a fresh encoder with this multiple of the default channels
    /// instead (as a recipe's `width`).
    #[arg(long)]
    width: Option<f64>,
    /// Time an ensemble of this many students (at least one per encoder).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    members: u64,
}

/// The student timed: one network, or an ensemble.
enum Timed {
    One(Box<VisionStudent>),
    Many(Box<StudentEnsemble>),
}

impl Timed {
    fn step_features(&self, images: &ImageBatch, state: &[f32]) -> policy_tcn::Result<Vec<f32>> {
        match self {
            Timed::One(s) => s.step_features(images, state),
            Timed::Many(e) => e.step_features(images, state),
        }
    }

    fn push_and_act(&mut self, f: &[f32], actions: &mut [f32]) -> policy_tcn::Result<()> {
        match self {
            Timed::One(s) => {
                s.push(f);
                s.act_from_history(actions)
            }
            Timed::Many(e) => {
                e.push(f)?;
                e.act_from_history(actions)
            }
        }
    }

    fn reset_env(&mut self, i: usize) {
        match self {
            Timed::One(s) => s.reset_env(i),
            Timed::Many(e) => e.reset_env(i),
        }
    }
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let (n, steps) = (cli.envs, cli.steps);
    let registry = race_pipeline::registry::Registry::shipped()?;
    let encoders: Vec<Encoder> = match (cli.encoder.as_slice(), cli.width) {
        (_, Some(w)) => {
            anyhow::ensure!(
                w.is_finite() && w > 0.0,
                "--width must be a positive number, got {w}"
            );
            vec![Encoder::new(EncoderConfig::default().scaled(w), 0)?]
        }
        // The shipped encoder (a fresh one of the same shape if absent).
        ([], None) => vec![
            Encoder::load(registry.resolve("encoder"))
                .or_else(|_| Encoder::new(EncoderConfig::default(), 0))?,
        ],
        (names, None) => names
            .iter()
            .map(|name| Encoder::load(registry.resolve(name)))
            .collect::<byol_encoder::Result<Vec<_>>>()?,
    };
    let n_enc = encoders.len() as u64;
    anyhow::ensure!(
        cli.members >= n_enc,
        "--members {} is fewer than the {n_enc} encoders: every encoder needs a member",
        cli.members
    );
    let shapes: Vec<String> = encoders
        .iter()
        .map(|e| {
            let c = e.config();
            format!(
                "backbone {:?}, neck {}",
                c.backbone_channels, c.neck_channels
            )
        })
        .collect();
    let side = encoders[0].config().image_size;
    let tcn_for = |e: &Encoder, seed: u64| {
        let cfg = TcnConfig {
            embedding_dim: e.config().embedding_dim(),
            ..Default::default()
        };
        TcnStudent::new(cfg, seed)
    };
    let mut student = if cli.members == 1 {
        let encoder = encoders.into_iter().next().expect("one encoder");
        Timed::One(Box::new(VisionStudent::new(
            tcn_for(&encoder, 0)?,
            encoder,
        )?))
    } else {
        let members = (0..cli.members)
            .map(|k| {
                let e = (k % n_enc) as usize;
                Ok((e, tcn_for(&encoders[e], k)?))
            })
            .collect::<policy_tcn::Result<Vec<_>>>()?;
        Timed::Many(Box::new(StudentEnsemble::with_encoders(encoders, members)?))
    };
    let mut env_cfg = EnvConfig::for_track(Track::circle());
    env_cfg.init.along_track_prob = 1.0;
    // The camera renders at the encoders' image size.
    env_cfg.camera = gate_render::CameraConfig::square(side as u32);
    let mut env = RaceVecEnv::new(env_cfg, n, 0)?;
    let mut renderer = Renderer::new(RendererConfig {
        camera: env.config().camera,
        ..Default::default()
    })?;
    renderer.set_scene(&env.config().track.scene())?;
    let mut obs = vec![0.0; n * env.obs_dim()];
    env.reset(&mut obs)?;
    let mut buf = StepBuffers::new(n, env.obs_dim());
    let mut state = vec![0.0; n * STUDENT_STATE_DIM];
    let mut images = ImageBatch::default();
    let mut actions = vec![0.0; n * ACTION_DIM];
    let mut t = [Duration::ZERO; 4];
    let start = Instant::now();
    for k in 0..steps + 10 {
        if k == 10 {
            t = [Duration::ZERO; 4];
        }
        let a = Instant::now();
        renderer.render_into(&env.body_poses(), &RenderSettings::default(), &mut images)?;
        let b = Instant::now();
        env.write_student_state(&mut state)?;
        let f = student.step_features(&images, &state)?;
        let c = Instant::now();
        student.push_and_act(&f, &mut actions)?;
        let d = Instant::now();
        env.step(&actions, &mut buf)?;
        for i in 0..n {
            if buf.terminated[i] || buf.truncated[i] {
                student.reset_env(i);
            }
        }
        let e = Instant::now();
        for (slot, dt) in t.iter_mut().zip([b - a, c - b, d - c, e - d]) {
            *slot += dt;
        }
    }
    let total: Duration = t.iter().sum();
    let per = |d: Duration| d.as_secs_f64() * 1e3 / steps as f64;
    println!(
        "{n} envs, {steps} steps (after 10 warm-up), {} student{}: {:.0} env steps/s",
        cli.members,
        if cli.members == 1 { "" } else { "s" },
        (n * steps) as f64 / total.as_secs_f64()
    );
    println!(
        "encoder{} ({}): {:.0} images/s in the loop (encode stage incl. the TCN's per-frame features{})",
        if shapes.len() == 1 { "" } else { "s" },
        shapes.join("; "),
        (n * steps) as f64 / t[1].as_secs_f64(),
        if shapes.len() == 1 {
            ""
        } else {
            "; every encoder embeds each image"
        }
    );
    println!(
        "per batch step: render {:.2} ms, encode {:.2} ms, TCN {:.2} ms, physics + rewards {:.2} ms (wall {:.1} s)",
        per(t[0]),
        per(t[1]),
        per(t[2]),
        per(t[3]),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
