//! Distil the state-based teacher into the vision student (DAgger).
//!
//! `cargo run --release --example train_student [-- --track circle] [--rounds 10] [--envs 32] [--steps 300] [--updates 1600] [--lambda 0.1] [--augment 0.5] [--takeover 0.25] [--lr 1e-3] [--lr-final 1e-4] [--state-noise 0] [--init <student.safetensors>] [--beta-start 1] [--channels 64] [--history 16] [--scene-prob 0.5] [--blue-box-prob 0.5] [--min-blue-boxes 1] [--noise-prob 0.5] [--noise-max 0.25] [--select robust] [--hue-probe H] [--box-placements K] [--cutout-prob 0.5] [--max-cutouts 3] [--max-cutout-px 20] [--cutout-period 0] [--encoder models/encoder.safetensors] [--teacher models/teacher-<track>.safetensors] [--seed 0]`
//!
//! Loads the shipped teacher `models/teacher-<track>.safetensors` and the
//! frozen image encoder, and runs `policy_tcn::Dagger`: each round renders
//! the camera for every env at every control step, embeds the frames,
//! mixes teacher and student actions (β from 1 to 0 over the first rounds;
//! in half of the episodes, `--augment`, the student sees its frames
//! through the encoder's training augmentations), labels every step with the teacher's action and latent, aggregates and
//! retrains the TCN with `L_A + λ·L_E`. After every round the student
//! flies the evaluation protocol with the renderer in the loop (10
//! episodes, ±0.1 m start jitter); the best round is saved to
//! `models/student-<track>.safetensors` (`-lambda0` / `-noaug` /
//! `-<encoder name>` suffixes for the ablations) with a manifest (command, seed, git
//! revision, teacher, encoder, rounds, wall time, evaluation report).
//! Per-round metrics go to `results/train_student-<out name>.csv`
//! (`results/train_student-circle.csv` for `models/student-circle.safetensors`).
//!
//! `--takeover D` lets the teacher fly any rollout step where the
//! student's action is more than D (L2, normalised units) from its own
//! (SafeDAgger-style; the step is still recorded and labelled; `0` turns
//! it off), and `--lr-final F` anneals the learning rate from `--lr` (1e-3) to F
//! along a cosine within every round (see `policy_tcn::DaggerConfig`).
//! The defaults (1600 updates per round, takeover 0.25, final LR 1e-4,
//! the randomisation below, `--select robust`) are the settings of the
//! shipped circle and figure8 students; Split-S also takes `--steps 450`
//! (its lap is 8.8 s, longer than a 300-step rollout). With these
//! defaults a round took 185–205 s here (300 steps) while one other
//! training shared the two cores. `--state-noise S` adds Gaussian noise
//! of fixed std S to the student's sensed state in every rollout episode
//! (on top of `--noise-prob`). `--init S` continues from the student
//! checkpoint S (weights and input statistics) instead of a fresh
//! network, with a new aggregate; `--beta-start 0` then lets it fly alone
//! from the first round (a continuation on Split-S with `--lr 3e-4` fell
//! from 9/10 to 0/10 in its first round: the new aggregate holds only the
//! new rollouts). `--channels` and `--history` size the TCN
//! (`policy_tcn::TcnConfig`; ignored with `--init`, which keeps the
//! checkpoint's).
//!
//! Domain randomisation (`policy_tcn::SceneRandomization`): every 100
//! rollout steps the scene is redrawn, disturbed with probability
//! `--scene-prob` (then each of up to 60 blue boxes, up to 60 random
//! objects, a brightness in [0.4, 1.2] and a hue shift in ±0.5 is present
//! with probability 1/2); a share `--noise-prob` of the episodes feed the
//! student a state with Gaussian noise of a per-episode std uniform in
//! `[0, --noise-max]`. `--scene-prob 0 --noise-prob 0` turns both off.
//! `--blue-box-prob P` (0.5) is the chance that a disturbed period has
//! blue boxes and `--min-blue-boxes M` (1) their fewest (the count is
//! uniform in M..=60), for more exposure to the disturbance the students
//! handle worst.
//! The frames of the `--augment` episodes go through the encoder's
//! training augmentations (`byol_encoder::AugmentConfig`): a random
//! convolution and, with probability `--cutout-prob` (0.5), 1 to
//! `--max-cutouts` (3) rectangles of a random colour with sides up to
//! `--max-cutout-px` (20) px, one draw per episode; `--cutout-period K`
//! redraws the rectangles every K control steps (the convolution stays).
//! These, not the test-time disturbances, are what the paper trains with:
//! `--scene-prob 0 --select clean` keeps blue boxes, random objects,
//! brightness and hue out of training and of model selection, as in the
//! paper (state noise is still seen unless `--noise-prob 0`).
//! `--select robust` (the default) keeps, among the rounds with the most
//! clean successes, the one that succeeds most often in three probes run
//! after every round (60 blue boxes, 60 random objects, both placed with
//! seed 7, which the tables do not use; state noise 0.2); `--hue-probe H`
//! adds a fourth, the clean scene seen with hue shift H (its episodes
//! start from the per-round evaluation's seeds, not the tables');
//! `--box-placements K` runs the blue-box probe at K placements (seeds
//! 100, 101, …) instead of one; `--select clean`
//! keeps the fastest clean lap instead.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::io::Write;
use std::time::Instant;

use anyhow::{Context, Result};
use byol_encoder::Encoder;
use gate_render::{Renderer, RendererConfig};
use indicatif::ProgressBar;
use policy_tcn::{
    Dagger, DaggerConfig, MlpActorCritic, RoundStats, SceneRandomization, TcnConfig, TcnStudent,
    VisionStudent,
};
use race_env::{EnvConfig, EvalConfig, EvalReport, Track, evaluate_with_renderer};
use serde::Serialize;
use race_pipeline::cli::Flags;
use race_pipeline::manifest::{command_line, git_revision, renderer_label};

#[derive(Serialize)]
struct Manifest {
    command: String,
    seed: u64,
    git_revision: String,
    /// The rendering device of the rollouts and evaluations
    /// (`race_pipeline::manifest::renderer_label`).
    renderer: String,
    track: String,
    teacher: String,
    encoder: String,
    /// Student checkpoint the run started from (`--init`), if any.
    init: Option<String>,
    rounds_done: usize,
    best_round: usize,
    wall_time_s: f64,
    dagger: DaggerConfig,
    student: TcnConfig,
    rounds: Vec<RoundStats>,
    evaluation: EvalReport,
    /// How the kept round was chosen (`--select`).
    select: String,
    /// The kept round's robustness probes (empty with `--select clean`).
    probes: Vec<EvalReport>,
}

/// The robustness probes run after every round with `--select robust`:
/// 60 blue boxes, 60 random objects (placement seed 7, not the one the
/// tables use), and state noise of std 0.2, 10 episodes each; with
/// `hue = Some(h)` (`--hue-probe h`) one more, the scene seen with hue
/// shift `h`; with `box_placements = K > 0` (`--box-placements K`) the
/// blue-box probe runs at the K placements seeded 100, 101, … instead of
/// seed 7 (none of them the tables' seeds 0–7), since one placement says
/// little about the others.
fn probe_configs(base: &EvalConfig, hue: Option<f32>, box_placements: u64) -> Vec<EvalConfig> {
    let boxes_at = |seed: u64| {
        let mut boxes = base.clone();
        boxes.distractors.blue_boxes = 60;
        boxes.distractors.seed = seed;
        boxes
    };
    let mut probes = if box_placements == 0 {
        vec![boxes_at(7)]
    } else {
        (100..100 + box_placements).map(boxes_at).collect()
    };
    let mut objects = base.clone();
    objects.distractors.random_objects = 60;
    objects.distractors.seed = 7;
    let mut noise = base.clone();
    noise.env.disturbances.state_noise_std = 0.2;
    probes.extend([objects, noise]);
    if let Some(h) = hue {
        let mut hued = base.clone();
        hued.render.hue_shift = h;
        probes.push(hued);
    }
    probes
}

fn main() -> Result<()> {
    let flags = Flags::parse(&[
        "track",
        "rounds",
        "envs",
        "steps",
        "updates",
        "lambda",
        "encoder",
        "teacher",
        "seed",
        "out",
        "force",
        "augment",
        "takeover",
        "lr-final",
        "state-noise",
        "init",
        "beta-start",
        "channels",
        "history",
        "scene-prob",
        "noise-prob",
        "noise-max",
        "select",
        "lr",
        "cutout-period",
        "cutout-prob",
        "max-cutouts",
        "max-cutout-px",
        "blue-box-prob",
        "min-blue-boxes",
        "hue-probe",
        "box-placements",
    ])?;
    let track = Track::load(flags.get("track").unwrap_or("circle"))?;
    let rounds: usize = flags.parse_at_least("rounds", 10, 1)?;
    let seed: u64 = flags.parse_or("seed", 0)?;
    let lambda: f64 = flags.parse_or("lambda", DaggerConfig::default().lambda)?;
    let enc_path = flags
        .get("encoder")
        .unwrap_or("models/encoder.safetensors")
        .to_string();
    let default_teacher = race_pipeline::models::shipped_teacher_path(&track);
    let teacher_path = flags.get("teacher").unwrap_or(&default_teacher).to_string();
    // The shipped students see half their rollout episodes through the
    // encoder's training augmentations; `--augment 0` is the ablation.
    let augment: f64 = flags.parse_or("augment", 0.5)?;
    let mut suffix = String::new();
    if lambda == 0.0 {
        suffix += "-lambda0";
    }
    if augment == 0.0 {
        suffix += "-noaug";
    }
    let enc_stem = std::path::Path::new(&enc_path)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("encoder");
    if enc_stem != "encoder" {
        suffix += &format!("-{enc_stem}");
    }
    if teacher_path != default_teacher {
        let stem = std::path::Path::new(&teacher_path)
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("teacher");
        suffix += &format!("-from-{stem}");
    }
    let out = flags
        .get("out")
        .map(String::from)
        .unwrap_or(format!("models/student-{}{suffix}.safetensors", track.name));
    race_pipeline::cli::check_checkpoint_out(&out, flags.has("force"))?;
    let teacher = MlpActorCritic::load(&teacher_path).with_context(|| {
        format!(
            "no teacher for `{}` ({teacher_path}); train it with train_teacher",
            track.name
        )
    })?;
    let encoder = Encoder::load(&enc_path)
        .with_context(|| format!("loading {enc_path}; train it with train_encoder"))?;
    let tcn_cfg = TcnConfig {
        embedding_dim: encoder.config().embedding_dim(),
        latent_dim: teacher.latent_dim(),
        channels: flags.parse_or("channels", TcnConfig::default().channels)?,
        history: flags.parse_or("history", TcnConfig::default().history)?,
        ..Default::default()
    };
    let (tcn, tcn_cfg) = match flags.get("init") {
        Some(p) => {
            let t = TcnStudent::load(p).with_context(|| format!("loading --init {p}"))?;
            let c = t.config().clone();
            (t, c)
        }
        None => (TcnStudent::new(tcn_cfg.clone(), seed)?, tcn_cfg),
    };
    let mut student = VisionStudent::new(tcn, encoder)?;
    let aug_default = byol_encoder::AugmentConfig::default();
    let dcfg = DaggerConfig {
        envs: flags.parse_or("envs", 32)?,
        steps_per_round: flags.parse_or("steps", 300)?,
        updates: flags.parse_or("updates", 1600)?,
        augment_prob: augment,
        augment: byol_encoder::AugmentConfig {
            cutout_prob: flags.parse_or("cutout-prob", aug_default.cutout_prob)?,
            max_cutouts: flags.parse_or("max-cutouts", aug_default.max_cutouts)?,
            max_cutout_px: flags.parse_or("max-cutout-px", aug_default.max_cutout_px)?,
            ..aug_default
        },
        cutout_period_steps: flags.parse_or("cutout-period", 0)?,
        beta_start: flags.parse_or("beta-start", 1.0)?,
        takeover: flags.parse_or("takeover", 0.25)?,
        // `--lr-final 1e-3` (= lr) turns the annealing off.
        lr_final: Some(flags.parse_or("lr-final", 1e-4)?),
        lr: flags.parse_or("lr", DaggerConfig::default().lr)?,
        lambda,
        scene: SceneRandomization {
            prob: flags.parse_or("scene-prob", 0.5)?,
            blue_box_prob: flags.parse_or("blue-box-prob", 0.5)?,
            min_blue_boxes: flags.parse_or("min-blue-boxes", 1)?,
            ..Default::default()
        },
        state_noise_prob: flags.parse_or("noise-prob", 0.5)?,
        state_noise_max: flags.parse_or("noise-max", DaggerConfig::default().state_noise_max)?,
        ..Default::default()
    };
    let select = flags.get("select").unwrap_or("robust").to_string();
    anyhow::ensure!(
        select == "robust" || select == "clean",
        "--select must be `robust` or `clean`, got `{select}`"
    );
    let mut env_cfg = EnvConfig::for_track(track.clone());
    // Half of the rollouts start along the track, so every segment is seen
    // from the first round on.
    env_cfg.init.along_track_prob = 0.5;
    env_cfg.disturbances.state_noise_std = flags.parse_or("state-noise", 0.0)?;
    let mut dagger = Dagger::new(&student, dcfg.clone(), env_cfg, seed)?;
    let mut renderer = Renderer::new(RendererConfig::default())?;
    let mut eval_cfg = EvalConfig::for_track(track.clone());
    eval_cfg.seed = seed + 1000;
    let hue_probe: Option<f32> = match flags.get("hue-probe") {
        None => None,
        Some(_) => {
            let h: f32 = flags.parse_or("hue-probe", 0.0)?;
            anyhow::ensure!(
                h.is_finite() && (-1.0..=1.0).contains(&h),
                "--hue-probe must be a hue shift in [-1, 1] (fraction of the wheel), got {h}"
            );
            anyhow::ensure!(
                select == "robust",
                "--hue-probe needs --select robust (the probes pick the kept round)"
            );
            Some(h)
        }
    };
    let box_placements: u64 = flags.parse_or("box-placements", 0)?;
    anyhow::ensure!(
        box_placements == 0 || select == "robust",
        "--box-placements needs --select robust (the probes pick the kept round)"
    );
    let probes = if select == "robust" {
        probe_configs(&eval_cfg, hue_probe, box_placements)
    } else {
        Vec::new()
    };
    std::fs::create_dir_all("results")?;
    // Named after the output, so runs with different `--out` do not share it.
    let out_stem = std::path::Path::new(&out)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("student")
        .trim_start_matches("student-")
        .to_string();
    let csv_path = format!("results/train_student-{out_stem}.csv");
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(&csv_path).with_context(|| format!("creating {csv_path}"))?,
    );
    writeln!(
        csv,
        "round,beta,samples,action_loss,latent_loss,fresh_action_loss,episodes,finished,teacher_share,disturbed_share,noisy_share,rollout_steps_per_s,eval_successes,eval_lap_time_s,probe_successes,wall_s"
    )?;
    println!(
        "track {}: teacher {teacher_path}, encoder {enc_path} (z = {}), {rounds} rounds × {} envs × {} steps, λ = {lambda}",
        track.name, tcn_cfg.embedding_dim, dcfg.envs, dcfg.steps_per_round
    );
    let bar = ProgressBar::new(rounds as u64);
    let t0 = Instant::now();
    let mut best: Option<(EvalReport, usize)> = None;
    let mut best_round = 0;
    let mut all = Vec::new();
    for r in 0..rounds {
        let s = dagger.round(&mut student, &teacher, &mut renderer)?;
        let report = evaluate_with_renderer(&mut student, &eval_cfg, Some(&mut renderer))?;
        let probe_reports = probes
            .iter()
            .map(|p| evaluate_with_renderer(&mut student, p, Some(&mut renderer)))
            .collect::<race_env::Result<Vec<_>>>()?;
        let probe_ok: usize = probe_reports.iter().map(|p| p.successes).sum();
        writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.0},{},{},{},{:.1}",
            r,
            s.beta,
            s.samples,
            s.action_loss,
            s.latent_loss,
            s.fresh_action_loss,
            s.episodes,
            s.finished,
            s.teacher_share,
            s.disturbed_share,
            s.noisy_share,
            s.rollout_steps_per_s,
            report.successes,
            report.lap_time_mean_s.map_or(f64::NAN, |l| l),
            probe_ok,
            t0.elapsed().as_secs_f64()
        )?;
        csv.flush()?;
        let reasons: Vec<String> = report
            .failures
            .iter()
            .take(3)
            .map(|f| format!("{}@g{} t={:.1}", f.reason, f.gate_index, f.time_s))
            .collect();
        let line = format!(
            "round {r}: β {:.2} samples {} L_A {:.4} L_E {:.4} fresh L_A {:.4} | {}/{} finished, teacher {:.0} % | {:.0} steps/s | eval {}/10 lap {:?} probes {}/{} | {:.0} s {}",
            s.beta,
            s.samples,
            s.action_loss,
            s.latent_loss,
            s.fresh_action_loss,
            s.finished,
            s.episodes,
            100.0 * s.teacher_share,
            s.rollout_steps_per_s,
            report.successes,
            report.lap_time_mean_s.map(|l| (l * 100.0).round() / 100.0),
            probe_ok,
            10 * probes.len(),
            t0.elapsed().as_secs_f64(),
            reasons.join(", ")
        );
        if bar.is_hidden() {
            println!("{line}");
        } else {
            bar.println(line);
        }
        bar.inc(1);
        all.push(s);
        // Clean successes first; with `--select robust` then the probes'
        // successes; then the clean lap time.
        let better = match &best {
            None => true,
            Some((b, bp)) => {
                if report.successes != b.successes {
                    report.successes > b.successes
                } else if probe_ok != *bp {
                    probe_ok > *bp
                } else {
                    report.better_than(Some(b))
                }
            }
        };
        if better {
            best_round = r;
            let card = serde_json::to_string_pretty(&Manifest {
                command: command_line(),
                seed,
                git_revision: git_revision(),
                renderer: renderer_label(&renderer),
                track: track.name.clone(),
                teacher: teacher_path.clone(),
                encoder: enc_path.clone(),
                init: flags.get("init").map(String::from),
                rounds_done: r + 1,
                best_round,
                wall_time_s: t0.elapsed().as_secs_f64(),
                dagger: dcfg.clone(),
                student: tcn_cfg.clone(),
                rounds: all.clone(),
                evaluation: report.clone(),
                select: select.clone(),
                probes: probe_reports.clone(),
            })?;
            // Weights, configuration and card in one file, written as one unit.
            student.tcn.save_with_card(&out, Some(&card))?;
            best = Some((report, probe_ok));
        }
    }
    bar.finish();
    if let Some((r, _)) = best {
        println!("best round {best_round} -> {out}");
        println!("{}\n{}", EvalReport::markdown_header(), r.markdown_row());
    }
    Ok(())
}
