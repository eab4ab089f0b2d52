//! Train the state-based teacher with PPO on one track.
//!
//! `cargo run --release --example train_teacher -- --track circle|figure8|splits [--steps 20000000] [--seed 0] [--envs 128] [--no-perception] [--perception-weight 0.005] [--progress center-line|gate-distance] [--after-gate-prob 0.3] [--collision-margin 0.15] [--init teacher.safetensors] [--patience N] [--episode-s S] [--time-limit S] [--out path] [--force]`
//!
//! Trains `policy_tcn::MlpActorCritic` (43 → 128 → 128 → 4, ReLU) with the
//! progress + perception-aware reward (the paper's teacher; `--no-perception`
//! for the ablation, `--perception-weight W` to set its weight per step; `--progress gate-distance` rewards the decrease of the
//! distance to the target gate instead of the centre-line progress, which the
//! Figure8 and Split-S teachers need; `--after-gate-prob p` starts a share
//! `p` of the episodes just after a random gate, flying on, which the Split-S
//! teacher needs to learn what follows its stacked gates; `--collision-margin m`
//! counts passing within `m` of a gate's frame as a collision, in training
//! and in the checkpoint evaluation, so the teacher keeps that much room to
//! spare, which a student imitating it under disturbances needs; `--init`
//! fine-tunes a trained teacher instead of starting from scratch), starting
//! half of the episodes spread along the track. Training episodes last
//! `--episode-s` (default 10 s, longer on tracks over 70 m:
//! `race_env::Track::train_episode_s`), evaluation episodes `--time-limit`
//! (default 60 s, or 0.5 s per metre of path beyond 120 m:
//! `Track::eval_time_limit_s`).
//! Every `--eval-every` iterations (default 10) it runs the evaluation
//! protocol (10 episodes, ±0.1 m start jitter) and keeps the best checkpoint
//! (success first, then lap time; gates passed while no lap succeeds) in `models/teacher-<track>.safetensors`
//! (`-noperc` suffix for the ablation) with its JSON config and a manifest
//! `…-manifest.json` (command, seed, git revision, steps, wall time,
//! evaluation report). `--patience N` stops the run once the best
//! checkpoint succeeds 10/10 and N evaluations in a row have not bettered
//! it (default 0: run all `--steps`; the learning rate still anneals over
//! `--steps`). Per-iteration metrics go to
//! `results/train_teacher-<track>.csv` (with `--out X.safetensors`, to
//! `X-train.csv`). An existing checkpoint (a shipped model) is never
//! overwritten without `--force`. On this 2-core machine one million
//! env steps take about a minute.

use std::time::Instant;

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use policy_tcn::{MlpActorCritic, MlpConfig};
use ppo::{Control, Ppo, PpoConfig};
use race_env::{
    BaselinePolicy, EnvConfig, EvalConfig, EvalReport, ProgressMode, RaceVecEnv, Track, evaluate,
};
use serde::Serialize;
use race_pipeline::cli::Flags;
use race_pipeline::manifest::{command_line, git_revision};

#[derive(Serialize)]
struct Manifest {
    command: String,
    seed: u64,
    git_revision: String,
    track: String,
    perception_reward: bool,
    /// The teacher this one was fine-tuned from (`--init`).
    init: Option<String>,
    env_steps: u64,
    best_at_env_steps: u64,
    wall_time_s: f64,
    ppo: PpoConfig,
    model: MlpConfig,
    env: EnvConfig,
    evaluation: EvalReport,
    baseline_lap_time_s: Option<f64>,
}

fn main() -> Result<()> {
    let flags = Flags::parse(&[
        "track",
        "steps",
        "seed",
        "envs",
        "eval-every",
        "no-perception",
        "perception-weight",
        "progress",
        "after-gate-prob",
        "collision-margin",
        "init",
        "out",
        "force",
        "patience",
        "episode-s",
        "time-limit",
    ])?;
    let track = Track::load(flags.get("track").unwrap_or("circle"))?;
    let steps: u64 = flags.parse_at_least("steps", 20_000_000, 1)?;
    let seed: u64 = flags.parse_or("seed", 0)?;
    let n_envs: usize = flags.parse_at_least("envs", 128, 1)?;
    let eval_every: usize = flags.parse_at_least("eval-every", 10, 1)?;
    // 0: run all `--steps`.
    let patience: usize = flags.parse_or("patience", 0)?;
    let perception = !flags.has("no-perception");
    let suffix = if perception { "" } else { "-noperc" };
    let out = flags
        .get("out")
        .map(String::from)
        .unwrap_or(format!("models/teacher-{}{suffix}.safetensors", track.name));
    race_pipeline::cli::check_checkpoint_out(&out, flags.has("force"))?;

    let mut env_cfg = EnvConfig::for_track(track.clone());
    env_cfg.init.along_track_prob = 0.5;
    env_cfg.init.after_gate_prob = flags.parse_or("after-gate-prob", 0.0)?;
    if env_cfg.init.after_gate_prob > 0.0 {
        // Share the curriculum starts between the two kinds.
        env_cfg.init.along_track_prob = 0.5 * (1.0 - env_cfg.init.after_gate_prob).min(1.0);
    }
    env_cfg.collision_margin_m = flags.parse_or("collision-margin", 0.0)?;
    // 10 s, longer on tracks over 70 m (`Track::train_episode_s`).
    env_cfg.max_episode_s = flags.parse_or("episode-s", track.train_episode_s())?;
    // In training, crossing the target gate's plane anywhere outside its
    // frame ends the episode: overshooting a gate must cost the crash
    // penalty, or PPO learns to hover past it (evaluation keeps 4 m).
    env_cfg.miss_margin_m = 1000.0;
    if !perception {
        env_cfg.reward.perception = 0.0;
    } else if flags.get("perception-weight").is_some() {
        let w: f32 = flags.parse_or("perception-weight", env_cfg.reward.perception)?;
        anyhow::ensure!(
            w.is_finite() && w > 0.0,
            "--perception-weight must be finite and > 0 (use --no-perception for 0), got {w}"
        );
        env_cfg.reward.perception = w;
    }
    env_cfg.reward.progress_mode = match flags.get("progress").unwrap_or("center-line") {
        "center-line" => ProgressMode::CenterLine,
        "gate-distance" => ProgressMode::GateDistance,
        other => anyhow::bail!("--progress must be center-line or gate-distance, got {other:?}"),
    };
    let mut env = RaceVecEnv::new(env_cfg.clone(), n_envs, seed)?;
    // Start from the hover action, so the untrained policy does not shoot
    // into the ceiling (action 0 is mid-range thrust, about 2.3 g).
    let hover = env
        .action_mapping()
        .to_action(quad_dynamics::GRAVITY_M_S2 as f32, [0.0; 3]);
    // Small initial thrust noise (σ = 0.15, ≈ 3.4 m/s²): hover sits near the
    // bottom of the thrust range, so wide noise clipped at −1 would bias
    // the mean thrust upward and the untrained policy would climb.
    let (model, model_cfg) = match flags.get("init") {
        // Fine-tune a trained teacher (e.g. with a collision margin).
        Some(p) => {
            let m = MlpActorCritic::load(p).with_context(|| format!("--init {p}"))?;
            let c = m.config().clone();
            (m, c)
        }
        None => {
            let c = MlpConfig {
                init_action_bias: Some(hover.to_vec()),
                init_log_std_per_dim: Some(vec![
                    0.15f32.ln(),
                    0.3f32.ln(),
                    0.3f32.ln(),
                    0.3f32.ln(),
                ]),
                // Initial weights from the run's seed.
                init_seed: seed,
                ..Default::default()
            };
            (MlpActorCritic::new(c.clone())?, c)
        }
    };
    let ppo_cfg = PpoConfig {
        rollout_steps: 64,
        minibatch: 2048,
        ..Default::default()
    };
    let mut ppo = Ppo::new(model, ppo_cfg, seed)?;

    let mut eval_cfg = EvalConfig::for_track(track.clone());
    eval_cfg.env.reward = env_cfg.reward;
    eval_cfg.env.collision_margin_m = env_cfg.collision_margin_m;
    eval_cfg.seed = seed + 1000;
    eval_cfg.env.max_episode_s = flags.parse_or("time-limit", track.eval_time_limit_s())?;
    let mut baseline = BaselinePolicy::new(&track, &eval_cfg.env.airframe, Default::default())?;
    // The baseline's lap without the margin (it flies close to the frames).
    let mut base_cfg = eval_cfg.clone();
    base_cfg.env.collision_margin_m = 0.0;
    let baseline_lap = evaluate(&mut baseline, &base_cfg)?.lap_time_mean_s;
    println!(
        "track {}: baseline lap {:?} s; training {steps} steps on {n_envs} envs (perception reward {perception})",
        track.name, baseline_lap
    );

    std::fs::create_dir_all("results")?;
    // The training log follows `--out` (beside it); the default run's goes
    // to `results/`.
    let csv_path = match flags.get("out") {
        Some(o) => o.replace(".safetensors", "-train.csv"),
        None => format!("results/train_teacher-{}{suffix}.csv", track.name),
    };
    if let Some(d) = std::path::Path::new(&csv_path).parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(&csv_path).with_context(|| format!("creating {csv_path}"))?,
    );
    let bar = ProgressBar::new(steps);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps {msg}")?
            .progress_chars("=> "),
    );
    let t0 = Instant::now();
    let mut best: Option<EvalReport> = None;
    let mut best_steps = 0u64;
    let mut last_steps = 0u64;
    let mut since_best = 0usize;
    let mut stopped_early = false;
    ppo.train(&mut env, steps, Some(&mut csv), |log, model| {
        bar.set_position(log.env_steps);
        last_steps = log.env_steps;
        let mut msg = format!(
            "ret {:.1} succ {:.2} lap {:.2} kl {:.3} {:.0} sps",
            log.mean_return,
            log.summary("success_rate"),
            log.summary("lap_time_s"),
            log.approx_kl,
            log.env_steps_per_s
        );
        if (log.iteration + 1) % eval_every == 0 {
            let mut policy = model;
            let report =
                evaluate(&mut policy, &eval_cfg).map_err(|e| ppo::PpoError::Env(Box::new(e)))?;
            msg += &format!(
                " | eval {}/10 lap {:?}",
                report.successes,
                report.lap_time_mean_s.map(|l| (l * 100.0).round() / 100.0)
            );
            let reasons: Vec<String> = report
                .failures
                .iter()
                .take(3)
                .map(|f| {
                    format!(
                        "{}@g{}({:.1},{:.1},{:.1})",
                        f.reason, f.gate_index, f.position_m[0], f.position_m[1], f.position_m[2]
                    )
                })
                .collect();
            if report.better_than(best.as_ref()) {
                best_steps = log.env_steps;
                let manifest = Manifest {
                    command: command_line(),
                    seed,
                    git_revision: git_revision(),
                    track: track.name.clone(),
                    perception_reward: perception,
                    init: flags.get("init").map(String::from),
                    env_steps: log.env_steps,
                    best_at_env_steps: best_steps,
                    wall_time_s: t0.elapsed().as_secs_f64(),
                    ppo: ppo_cfg,
                    model: model_cfg.clone(),
                    env: env_cfg.clone(),
                    evaluation: report.clone(),
                    baseline_lap_time_s: baseline_lap,
                };
                // Weights, configuration and card in one file, written as one unit.
                let card = serde_json::to_string_pretty(&manifest)
                    .map_err(|e| ppo::PpoError::Io(e.to_string()))?;
                model
                    .save_with_card(&out, Some(&card))
                    .map_err(ppo::PpoError::model)?;
                best = Some(report);
                since_best = 0;
            } else {
                since_best += 1;
            }
            let line = format!(
                "{:>9} steps {:>5.0} s: {msg} {}",
                log.env_steps,
                t0.elapsed().as_secs_f64(),
                reasons.join(",")
            );
            if bar.is_hidden() {
                println!("{line}")
            } else {
                bar.println(line)
            }
        }
        bar.set_message(msg);
        let converged = best
            .as_ref()
            .is_some_and(|b| b.successes == eval_cfg.episodes);
        if patience > 0 && converged && since_best >= patience {
            stopped_early = true;
            return Ok(Control::Stop);
        }
        Ok(Control::Continue)
    })?;
    bar.finish();
    let wall = t0.elapsed().as_secs_f64();
    println!("trained {last_steps} steps in {wall:.0} s");
    if stopped_early {
        println!(
            "stopped: {patience} evaluations without a better checkpoint since it reached 10/10"
        );
    }
    match best {
        Some(r) => {
            println!("best checkpoint at {best_steps} steps -> {out}");
            println!("{}\n{}", EvalReport::markdown_header(), r.markdown_row());
            if let (Some(l), Some(b)) = (r.lap_time_mean_s, baseline_lap) {
                println!(
                    "lap time {:.2} s vs baseline {b:.2} s ({:+.0} %)",
                    l,
                    100.0 * (l / b - 1.0)
                );
            }
        }
        None => println!("no evaluation ran (fewer than {eval_every} iterations)"),
    }
    Ok(())
}
