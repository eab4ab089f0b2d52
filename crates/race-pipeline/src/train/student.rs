//! DAgger distillation of the teacher into the vision student from a
//! [`StudentRecipe`].
//!
//! Each round renders the camera for every env at every control step,
//! embeds the frames with the frozen encoder, mixes teacher and student
//! actions (β from `beta_start` to 0 over `beta_rounds`; in a share
//! `augment` of the episodes the student sees its frames through the
//! encoder's training augmentations), labels every step with the teacher's
//! action and latent, aggregates and retrains the TCN with `L_A + λ·L_E`
//! (`policy_tcn::Dagger`). After every round the student flies the
//! evaluation protocol (10 episodes, seeds `seed + 1000`, never the
//! tables'), and with `select = robust` the probes of [`probe_configs`],
//! with `select = augmented` the student on augmented views
//! ([`augmented_probe_configs`], [`policy_tcn::AugmentedViews`]); the best
//! round is kept with its [`ModelCard`].
//!
//! Domain randomisation (`policy_tcn::SceneRandomization`, a positive
//! `scene_prob`) shows the student blue boxes, random objects, brightness
//! and hue changes at other placements and levels than the tables': a
//! recipe with it is labelled "disturbances seen". `scene_prob = 0` with
//! `select = clean` or `select = augmented` keeps every test disturbance
//! out of training and model selection, as in the paper (state noise is
//! still seen unless `noise_prob = 0`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use byol_encoder::Encoder;
use gate_render::{Renderer, RendererConfig};
use indicatif::ProgressBar;
use policy_tcn::{
    AugmentedViews, Dagger, DaggerConfig, EmbeddingMix, MlpActorCritic, PatchMix,
    SceneRandomization, TcnConfig, TcnStudent, VisionStudent,
};
use race_env::{EnvConfig, EvalConfig, EvalReport, Track, evaluate_with_renderer};

use crate::card::{
    CardDetails, CardRecipe, ModelCard, ModelKind, Parents, Provenance, StudentDetails,
};
use crate::recipe::{EnsembleRecipe, Select, StudentOverrides, StudentRecipe};
use crate::registry::Registry;

/// The robustness probes run after every round with `select = robust`: 60
/// blue boxes, 60 random objects (placement seed 7, not one the tables
/// use), and state noise of std 0.2, 10 episodes each; with `hue = Some(h)`
/// one more, the scene seen with hue shift `h`; with `box_placements = K >
/// 0` the blue-box probe runs at the K placements seeded 100, 101, …
/// instead of seed 7 (none of them the tables' seeds 0–7).
pub fn probe_configs(base: &EvalConfig, hue: Option<f32>, box_placements: u64) -> Vec<EvalConfig> {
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

/// The augmented-view probes run after every round with `select =
/// augmented`: three clean evaluations (10 episodes each, start seeds
/// `base.seed + 1000 + k`, none of them the tables') in which the student
/// sees every frame through the recipe's augmentations, seeded per probe.
pub fn augmented_probe_configs(base: &EvalConfig) -> Vec<EvalConfig> {
    (0..3)
        .map(|k| {
            let mut p = base.clone();
            p.seed = base.seed + 1000 + k;
            p
        })
        .collect()
}

/// Everything a student run is built from, derived from its recipe.
pub struct StudentSetup {
    /// The track.
    pub track: Track,
    /// The teacher's checkpoint.
    pub teacher_path: PathBuf,
    /// The encoder's checkpoint.
    pub encoder_path: PathBuf,
    /// The checkpoint `init` names, resolved.
    pub init: Option<PathBuf>,
    /// DAgger's settings.
    pub dagger: DaggerConfig,
    /// The TCN (the `init` checkpoint's when continuing).
    pub tcn: TcnConfig,
    /// The rollout env.
    pub env: EnvConfig,
    /// The per-round evaluation.
    pub eval: EvalConfig,
    /// The per-round probes (empty with `select = clean`).
    pub probes: Vec<EvalConfig>,
    /// Whether the probes are flown on augmented views (`select =
    /// augmented`) rather than on the scene they describe.
    pub augmented_probes: bool,
}

/// Derives DAgger's, the TCN's, the env's and the evaluations' settings
/// of `recipe` (the one place they are derived).
pub fn setup(recipe: &StudentRecipe, registry: &Registry) -> Result<StudentSetup> {
    let track = Track::load(&recipe.track)?;
    let teacher_path = registry.resolve(&recipe.teacher);
    let encoder_path = registry.resolve(&recipe.encoder);
    let teacher = crate::models::load_teacher(&teacher_path)?;
    let encoder = Encoder::load(&encoder_path)
        .with_context(|| format!("loading the encoder {}", encoder_path.display()))?;
    let init = recipe.init.as_deref().map(|r| registry.resolve(r));
    let tcn = match &init {
        Some(p) => TcnStudent::load(p)
            .with_context(|| format!("loading init {}", p.display()))?
            .config()
            .clone(),
        None => TcnConfig {
            embedding_dim: encoder.config().embedding_dim(),
            latent_dim: teacher.latent_dim(),
            channels: recipe.channels,
            history: recipe.history,
            ..Default::default()
        },
    };
    let dagger = DaggerConfig {
        envs: recipe.envs,
        steps_per_round: recipe.steps,
        updates: recipe.updates,
        augment_prob: recipe.augment,
        augment: byol_encoder::AugmentConfig {
            random_conv_prob: recipe.random_conv_prob,
            cutout_prob: recipe.cutout_prob,
            max_cutouts: recipe.max_cutouts,
            max_cutout_px: recipe.max_cutout_px,
            min_cutout_px: recipe
                .min_cutout_px
                .unwrap_or(byol_encoder::AugmentConfig::default().min_cutout_px),
            ..Default::default()
        },
        cutout_period_steps: recipe.cutout_period,
        beta_start: recipe.beta_start,
        beta_rounds: recipe.beta_rounds,
        takeover: recipe.takeover,
        lr: recipe.lr,
        lr_final: Some(recipe.lr_final),
        lambda: recipe.lambda,
        scene: SceneRandomization {
            prob: recipe.scene_prob,
            blue_box_prob: recipe.blue_box_prob,
            min_blue_boxes: recipe.min_blue_boxes,
            ..Default::default()
        },
        state_noise_prob: recipe.noise_prob,
        state_noise_max: recipe.noise_max,
        patch_mix: PatchMix {
            prob: recipe.patch_mix.unwrap_or(0.0),
            max_patches: recipe
                .max_patches
                .unwrap_or(PatchMix::default().max_patches),
            max_px: recipe.max_patch_px.unwrap_or(PatchMix::default().max_px),
            ..Default::default()
        },
        embedding_mix: EmbeddingMix {
            prob: recipe.embedding_mix.unwrap_or(0.0),
            max_weight: recipe
                .embedding_mix_weight
                .unwrap_or(EmbeddingMix::default().max_weight),
            ..Default::default()
        },
        grad_shards: recipe.grad_shards.unwrap_or(1),
        ..Default::default()
    };
    let mut env = EnvConfig::for_track(track.clone());
    // Half of the rollouts start along the track, so every segment is seen
    // from the first round on.
    env.init.along_track_prob = 0.5;
    env.disturbances.state_noise_std = recipe.state_noise;
    // The camera renders at the encoder's input size.
    env.camera = gate_render::CameraConfig::square(encoder.config().image_size as u32);
    let mut eval = EvalConfig::for_track(track.clone());
    eval.env.camera = env.camera;
    eval.seed = recipe.seed + 1000;
    let probes = match recipe.select {
        Select::Robust => probe_configs(&eval, recipe.hue_probe, recipe.box_placements),
        Select::Augmented => augmented_probe_configs(&eval),
        Select::Clean => Vec::new(),
    };
    Ok(StudentSetup {
        track,
        teacher_path,
        encoder_path,
        init,
        dagger,
        tcn,
        env,
        eval,
        probes,
        augmented_probes: recipe.select == Select::Augmented,
    })
}

/// What a student run produced.
pub struct StudentOutcome {
    /// The kept round's clean evaluation (`None`: no round ran).
    pub best: Option<EvalReport>,
    /// The kept round.
    pub best_round: usize,
}

/// Runs DAgger from `recipe`, keeping the best round at `out` (weights +
/// card) and per-round metrics in `csv`; with `rounds_dir`, every round's
/// weights and card too, as `<rounds_dir>/round-<r>.safetensors` (to
/// compare selection rules after the fact). While the run lasts the best
/// round so far is kept at [`partial_path`]`(out)`, moved to `out` only
/// once every round has run: a checkpoint at `out` is a finished run, one
/// an interrupted run left behind is not mistaken for it.
pub fn train(
    recipe: &StudentRecipe,
    registry: &Registry,
    out: &Path,
    csv: &Path,
    rounds_dir: Option<&Path>,
) -> Result<StudentOutcome> {
    train_labelled(recipe, registry, out, csv, rounds_dir, None)
}

/// [`train`], with every printed line prefixed by `label` and no progress
/// bar when a label is given (members trained side by side share the
/// terminal).
fn train_labelled(
    recipe: &StudentRecipe,
    registry: &Registry,
    out: &Path,
    csv: &Path,
    rounds_dir: Option<&Path>,
    label: Option<&str>,
) -> Result<StudentOutcome> {
    let s = setup(recipe, registry)?;
    let teacher = MlpActorCritic::load(&s.teacher_path)?;
    let encoder = Encoder::load(&s.encoder_path)?;
    let tcn = match &s.init {
        Some(p) => TcnStudent::load(p)?,
        None => TcnStudent::new(s.tcn.clone(), recipe.seed)?,
    };
    let mut student = VisionStudent::new(tcn, encoder)?;
    let mut dagger = Dagger::new(&student, s.dagger.clone(), s.env.clone(), recipe.seed)?;
    let mut renderer = Renderer::new(RendererConfig {
        camera: s.env.camera,
        ..Default::default()
    })?;
    let mut log = super::create_log(csv)?;
    writeln!(
        log,
        "round,beta,samples,action_loss,latent_loss,fresh_action_loss,episodes,finished,teacher_share,disturbed_share,noisy_share,rollout_steps_per_s,eval_successes,eval_lap_time_s,probe_successes,wall_s,rollout_s,fit_s,eval_s"
    )?;
    let prefix = label.map(|l| format!("[{l}] ")).unwrap_or_default();
    println!(
        "{prefix}track {}: teacher {}, encoder {} (z = {}), {} rounds × {} envs × {} steps, λ = {}",
        s.track.name,
        s.teacher_path.display(),
        s.encoder_path.display(),
        s.tcn.embedding_dim,
        recipe.rounds,
        s.dagger.envs,
        s.dagger.steps_per_round,
        recipe.lambda
    );
    let bar = if label.is_some() {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(recipe.rounds as u64)
    };
    let t0 = Instant::now();
    let command = crate::manifest::command_line();
    let mut best: Option<(EvalReport, usize)> = None;
    let mut best_round = 0;
    let mut all = Vec::new();
    let partial = partial_path(out);
    for r in 0..recipe.rounds {
        let st = dagger.round(&mut student, &teacher, &mut renderer)?;
        let t_eval = Instant::now();
        let report = evaluate_with_renderer(&mut student, &s.eval, Some(&mut renderer))?;
        let mut probe_reports = Vec::with_capacity(s.probes.len());
        for p in &s.probes {
            probe_reports.push(if s.augmented_probes {
                let mut views = AugmentedViews::new(
                    &mut student,
                    s.dagger.augment,
                    s.dagger.cutout_period_steps,
                    p.seed,
                );
                evaluate_with_renderer(&mut views, p, Some(&mut renderer))?
            } else {
                evaluate_with_renderer(&mut student, p, Some(&mut renderer))?
            });
        }
        let probe_ok: usize = probe_reports.iter().map(|p| p.successes).sum();
        // The clean evaluation and the probes.
        let eval_s = t_eval.elapsed().as_secs_f64();
        writeln!(
            log,
            "{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.0},{},{},{},{:.1},{:.1},{:.1},{:.1}",
            r,
            st.beta,
            st.samples,
            st.action_loss,
            st.latent_loss,
            st.fresh_action_loss,
            st.episodes,
            st.finished,
            st.teacher_share,
            st.disturbed_share,
            st.noisy_share,
            st.rollout_steps_per_s,
            report.successes,
            report.lap_time_mean_s.map_or(f64::NAN, |l| l),
            probe_ok,
            t0.elapsed().as_secs_f64(),
            st.rollout_s,
            st.fit_s,
            eval_s
        )?;
        log.flush()?;
        let line = format!(
            "{prefix}round {r}: β {:.2} samples {} L_A {:.4} L_E {:.4} fresh L_A {:.4} | {}/{} finished, teacher {:.0} % | {:.0} steps/s | eval {}/10 lap {:?} probes {}/{} | rollout {:.0} s, fit {:.0} s, eval {:.0} s | {:.0} s",
            st.beta,
            st.samples,
            st.action_loss,
            st.latent_loss,
            st.fresh_action_loss,
            st.finished,
            st.episodes,
            100.0 * st.teacher_share,
            st.rollout_steps_per_s,
            report.successes,
            report.lap_time_mean_s.map(|l| (l * 100.0).round() / 100.0),
            probe_ok,
            10 * s.probes.len(),
            st.rollout_s,
            st.fit_s,
            eval_s,
            t0.elapsed().as_secs_f64(),
        );
        if bar.is_hidden() {
            println!("{line}");
        } else {
            bar.println(line);
        }
        bar.inc(1);
        all.push(st);
        let better = keeps_over(&report, probe_ok, best.as_ref().map(|(b, bp)| (b, *bp)));
        if better || rounds_dir.is_some() {
            let card = ModelCard {
                schema_version: crate::card::CARD_SCHEMA_VERSION,
                kind: ModelKind::Student,
                track: Some(s.track.name.clone()),
                parents: Parents {
                    teacher: Some(recipe.teacher.clone()),
                    encoder: Some(recipe.encoder.clone()),
                    init: recipe.init.clone(),
                },
                recipe: Some(CardRecipe::Student(recipe.clone())),
                provenance: Provenance {
                    command: command.clone(),
                    seed: recipe.seed,
                    git_revision: crate::manifest::git_revision(),
                    renderer: Some(crate::manifest::renderer_label(&renderer)),
                    wall_time_s: t0.elapsed().as_secs_f64(),
                },
                evaluation: Some(report.clone()),
                probes: probe_reports.clone(),
                details: CardDetails::Student(StudentDetails {
                    rounds_done: r + 1,
                    // The round these weights are from.
                    best_round: r,
                    select: recipe.select.label().into(),
                    dagger: s.dagger.clone(),
                    student: s.tcn.clone(),
                    rounds: all.clone(),
                    averaged_rounds: Vec::new(),
                }),
            };
            // Weights, configuration and card in one file, written as one unit.
            let card = card.to_json();
            if let Some(dir) = rounds_dir {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
                let p = dir.join(format!("round-{r}.safetensors"));
                student.tcn.save_with_card(&p, Some(&card))?;
            }
            if better {
                best_round = r;
                student.tcn.save_with_card(&partial, Some(&card))?;
                best = Some((report, probe_ok));
            }
        }
    }
    bar.finish();
    if best.is_some() {
        finish_partial(&partial, out)?;
    }
    Ok(StudentOutcome {
        best: best.map(|(r, _)| r),
        best_round,
    })
}

/// The selection rule of a student run: whether a round with clean
/// evaluation `report` and `probe_ok` probe successes replaces the kept
/// one `best` (its report and probe successes). Clean successes first;
/// then the probes' successes (none with `select = clean`); then the clean
/// lap time. Ties keep the earlier round.
pub fn keeps_over(
    report: &EvalReport,
    probe_ok: usize,
    best: Option<(&EvalReport, usize)>,
) -> bool {
    match best {
        None => true,
        Some((b, _)) if report.successes != b.successes => report.successes > b.successes,
        Some((_, bp)) if probe_ok != bp => probe_ok > bp,
        Some((b, _)) => report.better_than(Some(b)),
    }
}

/// Flies the saved student at `weights` through the augmented-view probes
/// of `select = augmented` for `recipe` (the recipe its card records):
/// three runs of 10 episodes at start seeds `seed` + 2000–2002, every
/// frame seen through the recipe's random convolution and cutout-color
/// ([`augmented_probe_configs`], [`AugmentedViews`]). No test disturbance
/// takes part, so the rule can be applied to the rounds of a run that
/// kept its round by clean laps, after the fact.
pub fn augmented_view_probes(
    recipe: &StudentRecipe,
    registry: &Registry,
    weights: &Path,
    renderer: &mut Renderer,
) -> Result<Vec<EvalReport>> {
    let s = setup(recipe, registry)?;
    let tcn = TcnStudent::load(weights)
        .with_context(|| format!("loading the student {}", weights.display()))?;
    let encoder = Encoder::load(&s.encoder_path)
        .with_context(|| format!("loading the encoder {}", s.encoder_path.display()))?;
    let mut student = VisionStudent::new(tcn, encoder)?;
    crate::models::ensure_camera(renderer, &s.eval.env.camera)?;
    augmented_probe_configs(&s.eval)
        .iter()
        .map(|p| {
            let mut views = AugmentedViews::new(
                &mut student,
                s.dagger.augment,
                s.dagger.cutout_period_steps,
                p.seed,
            );
            Ok(evaluate_with_renderer(&mut views, p, Some(&mut *renderer))?)
        })
        .collect()
}

/// The saved rounds of a run (`train_student --save-rounds DIR`): round
/// number and weights, in round order.
pub fn saved_rounds(dir: &Path) -> Result<Vec<(usize, PathBuf)>> {
    let mut rounds = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let p = e?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if let Some(r) = name
            .strip_prefix("round-")
            .and_then(|n| n.strip_suffix(".safetensors"))
            .and_then(|n| n.parse::<usize>().ok())
        {
            rounds.push((r, p));
        }
    }
    rounds.sort();
    if rounds.is_empty() {
        bail!(
            "{} holds no round-<r>.safetensors (written by train_student --save-rounds)",
            dir.display()
        );
    }
    Ok(rounds)
}

/// Averages the weights of the last `last` rounds a run saved in `dir`
/// ([`TcnStudent::average`]: stochastic weight averaging over the DAgger
/// rounds, which continue one another's training), flies the average
/// through the run's clean per-round evaluation (the recipe its last
/// round's card records; no test seed) and writes it to `out` with that
/// card, its evaluation, `averaged_rounds` and both commands. Returns the
/// card.
pub fn average_saved_rounds(
    dir: &Path,
    last: usize,
    registry: &Registry,
    out: &Path,
    renderer: &mut Renderer,
) -> Result<ModelCard> {
    let t0 = Instant::now();
    let rounds = saved_rounds(dir)?;
    if last == 0 || last > rounds.len() {
        bail!(
            "cannot average the last {last} rounds: {} holds {} (rounds {}–{})",
            dir.display(),
            rounds.len(),
            rounds[0].0,
            rounds[rounds.len() - 1].0
        );
    }
    let tail = &rounds[rounds.len() - last..];
    let models = tail
        .iter()
        .map(|(_, p)| {
            TcnStudent::load(p).with_context(|| format!("loading the round {}", p.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    let tcn = TcnStudent::average(&models.iter().collect::<Vec<_>>())?;
    let last_path = &tail[tail.len() - 1].1;
    let mut card = ModelCard::read(last_path)?;
    let Some(CardRecipe::Student(recipe)) = card.recipe.clone() else {
        bail!(
            "{}: its card records no student recipe",
            last_path.display()
        );
    };
    let CardDetails::Student(details) = &mut card.details else {
        bail!("{}: not a student's card", last_path.display());
    };
    details.averaged_rounds = tail.iter().map(|(r, _)| *r).collect();
    let s = setup(&recipe, registry)?;
    let encoder = Encoder::load(&s.encoder_path)
        .with_context(|| format!("loading the encoder {}", s.encoder_path.display()))?;
    let mut student = VisionStudent::new(tcn, encoder)?;
    crate::models::ensure_camera(renderer, &s.eval.env.camera)?;
    let report = evaluate_with_renderer(&mut student, &s.eval, Some(&mut *renderer))?;
    card.evaluation = Some(report);
    card.probes.clear();
    // The run's command, then this one: both are needed to rebuild it.
    card.provenance = Provenance {
        command: format!(
            "{} && {}",
            card.provenance.command,
            crate::manifest::command_line()
        ),
        seed: recipe.seed,
        git_revision: crate::manifest::git_revision(),
        renderer: Some(crate::manifest::renderer_label(renderer)),
        wall_time_s: card.provenance.wall_time_s + t0.elapsed().as_secs_f64(),
    };
    student.tcn.save_with_card(out, Some(&card.to_json()))?;
    Ok(card)
}

/// Where an ensemble written to `out` keeps the member of DAgger `seed`:
/// beside `out`, named after the member recipe's file — its own name for
/// the member recipe's own seed (the student that recipe trains alone),
/// `-s<seed>` appended for the others.
pub fn ensemble_member_path(
    out: &Path,
    member_recipe: &Path,
    recipe_seed: u64,
    seed: u64,
) -> PathBuf {
    let stem = member_recipe
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "student".into());
    let name = if seed == recipe_seed {
        format!("{stem}.safetensors")
    } else {
        format!("{stem}-s{seed}.safetensors")
    };
    out.with_file_name(name)
}

/// Where [`train`] keeps the best round while a run to `out` lasts:
/// `<stem>.partial.<ext>` beside it.
pub fn partial_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "student".into());
    let name = match out.extension() {
        Some(e) => format!("{stem}.partial.{}", e.to_string_lossy()),
        None => format!("{stem}.partial"),
    };
    out.with_file_name(name)
}

/// Moves the finished run's checkpoint at `partial` to `out`: first its
/// readable copies (configuration and card, replacing those of an older
/// `out`), then the weights, whose embedded card is the one loaders read.
fn finish_partial(partial: &Path, out: &Path) -> Result<()> {
    use byol_encoder::checkpoint::{card_copy_path, config_copy_path};
    let moves = [
        (config_copy_path(partial), config_copy_path(out)),
        (card_copy_path(partial), card_copy_path(out)),
        (partial.to_path_buf(), out.to_path_buf()),
    ];
    for (from, to) in moves {
        if from.exists() {
            std::fs::rename(&from, &to)
                .with_context(|| format!("moving {} to {}", from.display(), to.display()))?;
        }
    }
    Ok(())
}

/// Whether the checkpoint at `path` is the member `recipe` trains: its
/// card records the recipe's DAgger and network settings and its seed.
fn is_member_of(path: &Path, recipe: &StudentRecipe, registry: &Registry) -> Result<bool> {
    let card = ModelCard::read(path)?;
    let s = setup(recipe, registry)?;
    Ok(match &card.details {
        CardDetails::Student(d) => {
            d.dagger == s.dagger
                && d.student == s.tcn
                && card.provenance.seed == recipe.seed
                && registry.resolve(card.parent("encoder", path)?) == s.encoder_path
                && registry.resolve(card.parent("teacher", path)?) == s.teacher_path
        }
        _ => false,
    })
}

/// Trains the ensemble of the recipe file `file` ([`EnsembleRecipe`]):
/// one member per seed of each member recipe (`member_recipe`, then those
/// of `[[also]]`; with `overrides`, the seed replaced), each with its card
/// at [`ensemble_member_path`] — member recipes that name different
/// teachers, or share a file name (their members' names would collide),
/// are an error before any training — then the
/// ensemble file `out` (`.toml`, [`crate::models::EnsembleFile`]) listing
/// them, written as one unit. A member whose checkpoint already exists
/// with the card of that seed and those settings is kept, not retrained
/// (an interrupted ensemble resumes; a member interrupted mid-run left
/// only its [`partial_path`] and is trained again); one with another card is an error
/// unless `force`. `--seed` cannot be overridden (the recipe lists the
/// seeds). Returns the members' paths.
///
/// With `jobs > 1`, up to `jobs` members train side by side, each on its
/// own thread with its own rayon pool of `cores / jobs` threads (at least
/// one) and its own renderer; their lines are prefixed with the member's
/// name. A member's weights do not depend on this: a seeded run is the
/// same for any thread count, so each member equals the one trained alone
/// (test `members_side_by_side_equal_members_one_after_another`). On
/// two cores, DAgger's small matrix products keep one process per core
/// busier than two threads on one member's minibatch: three circle
/// members side by side ran their first round together in 98 s (33 s a
/// member; as three separate processes 108 s), against 40–46 s for one
/// member alone with its gradients in two slices (`grad_shards = 2`;
/// 2-vCPU AMD EPYC, back to back).
/// Should a member fail, the members already started finish, no new one
/// starts, and the first error is returned; the ensemble file is written
/// only once every member is trained.
pub fn train_ensemble(
    file: &Path,
    overrides: &StudentOverrides,
    registry: &Registry,
    out: &Path,
    rounds_dir: Option<&Path>,
    force: bool,
    jobs: usize,
) -> Result<Vec<PathBuf>> {
    if jobs == 0 {
        bail!("--jobs must be at least 1 (members trained side by side)");
    }
    let ens = EnsembleRecipe::load(file)?;
    if overrides.seed.is_some() {
        bail!(
            "{}: an ensemble recipe lists its seeds ({:?}); --seed does not apply",
            file.display(),
            ens.seeds
        );
    }
    if out.extension().is_none_or(|e| e != "toml") {
        bail!(
            "--out `{}` of an ensemble must end in `.toml`",
            out.display()
        );
    }
    let groups = ens.groups();
    // Every member is distilled from the same teacher, checked before any
    // training.
    let mut bases = Vec::with_capacity(groups.len());
    for g in &groups {
        let member_file = g.recipe_path(file);
        let base: StudentRecipe = crate::recipe::load(&member_file, overrides)?;
        let teacher = setup(&base, registry)?.teacher_path;
        if let Some((first, t)) = bases
            .first()
            .map(|(f, _, t): &(PathBuf, _, PathBuf)| (f, t))
            && *t != teacher
        {
            bail!(
                "{}: its member recipes name different teachers: {} names {}, {} names {}",
                file.display(),
                first.display(),
                t.display(),
                member_file.display(),
                teacher.display()
            );
        }
        if bases
            .iter()
            .any(|(f, _, _): &(PathBuf, _, _)| f.file_stem() == member_file.file_stem())
        {
            bail!(
                "{}: two member recipes are named {}: their members would share names",
                file.display(),
                member_file
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default()
            );
        }
        bases.push((member_file, base, teacher));
    }
    // The members in the recipe's order; those to train are `todo`.
    let mut members = Vec::new();
    let mut todo = Vec::new();
    for (g, (member_file, base, _)) in groups.iter().zip(&bases) {
        let stem = member_file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        for &seed in &g.seeds {
            let recipe = StudentRecipe {
                seed,
                ..base.clone()
            };
            let path = ensemble_member_path(out, member_file, base.seed, seed);
            if path.exists() {
                if is_member_of(&path, &recipe, registry)? {
                    println!(
                        "member {stem} seed {seed}: {} already trained, kept",
                        path.display()
                    );
                    members.push(path);
                    continue;
                }
                if !force {
                    bail!(
                        "{} exists but is not the seed-{seed} member of {} from {} (another card): pass --force to retrain it",
                        path.display(),
                        file.display(),
                        member_file.display()
                    );
                }
            }
            let partial = partial_path(&path);
            if partial.exists() {
                println!(
                    "member {stem} seed {seed}: {} is an interrupted run's, retrained",
                    partial.display()
                );
            }
            println!("member {stem} seed {seed} -> {}", path.display());
            let rounds = rounds_dir.map(|d| {
                if groups.len() == 1 {
                    d.join(format!("s{seed}"))
                } else {
                    d.join(format!("{stem}-s{seed}"))
                }
            });
            todo.push(MemberRun {
                recipe,
                path: path.clone(),
                rounds,
                label: format!("{stem} s{seed}"),
            });
            members.push(path);
        }
    }
    run_members(&todo, registry, jobs)?;
    write_ensemble_file(out, file, &members)?;
    Ok(members)
}

/// One member of an ensemble to train ([`train_ensemble`]).
struct MemberRun {
    recipe: StudentRecipe,
    path: PathBuf,
    rounds: Option<PathBuf>,
    label: String,
}

/// Trains `todo`, one after another (`jobs = 1`) or up to `jobs` side by
/// side, each with a rayon pool of its own.
fn run_members(todo: &[MemberRun], registry: &Registry, jobs: usize) -> Result<()> {
    let one = |m: &MemberRun, label: Option<&str>| {
        train_labelled(
            &m.recipe,
            registry,
            &m.path,
            &super::log_path(&m.path),
            m.rounds.as_deref(),
            label,
        )
        .with_context(|| format!("member {} ({})", m.label, m.path.display()))
        .map(|_| ())
    };
    let jobs = jobs.min(todo.len());
    if jobs <= 1 {
        return todo.iter().try_for_each(|m| one(m, None));
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / jobs).max(1);
    println!(
        "{} members, {jobs} side by side, {threads} thread(s) each",
        todo.len()
    );
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failed = std::sync::atomic::AtomicBool::new(false);
    let results: Vec<Result<()>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..jobs)
            .map(|_| {
                scope.spawn(|| -> Result<()> {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()
                        .context("building a member's thread pool")?;
                    use std::sync::atomic::Ordering::SeqCst;
                    while !failed.load(SeqCst) {
                        let Some(m) = todo.get(next.fetch_add(1, SeqCst)) else {
                            break;
                        };
                        if let Err(e) = pool.install(|| one(m, Some(&m.label))) {
                            failed.store(true, SeqCst);
                            return Err(e);
                        }
                    }
                    Ok(())
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| {
                w.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a member's thread panicked")))
            })
            .collect()
    });
    results.into_iter().collect()
}

/// Writes the ensemble file `out` listing `members` (by file name when
/// they sit beside it), as one unit.
pub fn write_ensemble_file(out: &Path, recipe: &Path, members: &[PathBuf]) -> Result<()> {
    let dir = out.parent().unwrap_or(Path::new(""));
    let list: Vec<String> = members
        .iter()
        .map(|m| {
            let shown = m.strip_prefix(dir).unwrap_or(m);
            format!("{:?}", shown.display().to_string())
        })
        .collect();
    let text = format!(
        "# A student ensemble, flown with the mean action of its members\n# (written by `train_student --recipe {}`).\nmembers = [{}]\n",
        recipe.display(),
        list.join(", ")
    );
    byol_encoder::checkpoint::write_atomic(out, text.as_bytes())
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recipe::load;

    /// Members are named after the member recipe; one already trained with
    /// the recipe's card is kept (no training runs here), one with another
    /// card is refused, and `--seed` does not apply to an ensemble.
    #[test]
    fn an_ensemble_keeps_trained_members_and_refuses_others() {
        let r = Registry::shipped().unwrap();
        let recipes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/recipes");
        let member = recipes.join("student-splits-unseen.toml");
        let out = Path::new("/x/ens.toml");
        assert_eq!(
            ensemble_member_path(out, &member, 0, 0),
            Path::new("/x/student-splits-unseen.safetensors")
        );
        assert_eq!(
            ensemble_member_path(out, &member, 0, 2),
            Path::new("/x/student-splits-unseen-s2.safetensors")
        );
        let dir = std::env::temp_dir().join(format!("vr-ensemble-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("ens-recipe.toml");
        std::fs::write(
            &file,
            format!(
                "member_recipe = {:?}\nseeds = [0]\n",
                member.display().to_string()
            ),
        )
        .unwrap();
        // The shipped Split-S student is seed 0 of its recipe: kept as is.
        let shipped = r.weights(r.get("student-splits-unseen").unwrap());
        std::fs::copy(&shipped, dir.join("student-splits-unseen.safetensors")).unwrap();
        let out = dir.join("ens.toml");
        let none = StudentOverrides::default();
        let m = train_ensemble(&file, &none, &r, &out, None, false, 1).unwrap();
        assert_eq!(m, vec![dir.join("student-splits-unseen.safetensors")]);
        assert_eq!(crate::models::student_members(&out).unwrap(), m);
        // Another recipe's student under a member's name is not kept.
        let circle = r.weights(r.get("student-circle-unseen").unwrap());
        std::fs::copy(&circle, dir.join("student-splits-unseen.safetensors")).unwrap();
        let e = train_ensemble(&file, &none, &r, &out, None, false, 1).unwrap_err();
        assert!(format!("{e:#}").contains("--force"), "{e:#}");
        let seeded = StudentOverrides {
            seed: Some(3),
            ..Default::default()
        };
        let e = train_ensemble(&file, &seeded, &r, &out, None, false, 1).unwrap_err();
        assert!(format!("{e:#}").contains("--seed"), "{e:#}");
        // Members of another teacher's recipe are refused before training.
        let mixed = dir.join("mixed-recipe.toml");
        std::fs::write(
            &mixed,
            format!(
                "member_recipe = {:?}\nseeds = [0]\n[[also]]\nmember_recipe = {:?}\nseeds = [0]\n",
                member.display().to_string(),
                recipes
                    .join("student-circle-unseen.toml")
                    .display()
                    .to_string()
            ),
        )
        .unwrap();
        let e = train_ensemble(&mixed, &none, &r, &out, None, false, 1).unwrap_err();
        assert!(format!("{e:#}").contains("different teachers"), "{e:#}");
        // Two member recipes of one file name would give members one name.
        let twin = dir.join("twin");
        std::fs::create_dir_all(&twin).unwrap();
        std::fs::copy(&member, twin.join("student-splits-unseen.toml")).unwrap();
        let twins = dir.join("twins-recipe.toml");
        std::fs::write(
            &twins,
            format!(
                "member_recipe = {:?}\nseeds = [0]\n[[also]]\nmember_recipe = \"twin/student-splits-unseen.toml\"\nseeds = [1]\n",
                member.display().to_string()
            ),
        )
        .unwrap();
        let e = train_ensemble(&twins, &none, &r, &out, None, false, 1).unwrap_err();
        assert!(format!("{e:#}").contains("share names"), "{e:#}");
        let e = train_ensemble(
            &file,
            &none,
            &r,
            &dir.join("ens.safetensors"),
            None,
            false,
            1,
        )
        .unwrap_err();
        assert!(format!("{e:#}").contains(".toml"), "{e:#}");
    }

    /// A run in progress keeps its best round beside its output, and
    /// finishing moves it (weights and readable copies) over the output.
    #[test]
    fn a_run_in_progress_writes_beside_its_output() {
        assert_eq!(
            partial_path(Path::new("/x/student-splits.safetensors")),
            Path::new("/x/student-splits.partial.safetensors")
        );
        assert_eq!(partial_path(Path::new("out")), Path::new("out.partial"));
        // Finishing moves the weights and both readable copies over an
        // older run's.
        let dir = std::env::temp_dir().join(format!("vr-partial-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("s.safetensors");
        let partial = partial_path(&out);
        for (name, text) in [
            ("s.safetensors", "old"),
            ("s.json", "old"),
            ("s-manifest.json", "old"),
            ("s.partial.safetensors", "new weights"),
            ("s.partial.json", "new config"),
            ("s.partial-manifest.json", "new card"),
        ] {
            std::fs::write(dir.join(name), text).unwrap();
        }
        finish_partial(&partial, &out).unwrap();
        let read = |n: &str| std::fs::read_to_string(dir.join(n)).unwrap();
        assert_eq!(read("s.safetensors"), "new weights");
        assert_eq!(read("s.json"), "new config");
        assert_eq!(read("s-manifest.json"), "new card");
        for n in [
            "s.partial.safetensors",
            "s.partial.json",
            "s.partial-manifest.json",
        ] {
            assert!(!dir.join(n).exists(), "{n} left behind");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Members trained side by side (`jobs = 2`, a one-thread pool each)
    /// are, tensor for tensor, the members trained one after another on
    /// the global pool; the two seeds' members differ.
    #[test]
    fn members_side_by_side_equal_members_one_after_another() {
        let r = Registry::shipped().unwrap();
        let recipes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/recipes");
        let member = recipes.join("student-circle-unseen-96-noise.toml");
        let dir = std::env::temp_dir().join(format!("vr-jobs-{}", std::process::id()));
        let file = dir.join("ens-recipe.toml");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            &file,
            format!(
                "member_recipe = {:?}\nseeds = [0, 1]\n",
                member.display().to_string()
            ),
        )
        .unwrap();
        let tiny = StudentOverrides {
            rounds: Some(1),
            envs: Some(2),
            steps: Some(12),
            updates: Some(3),
            ..Default::default()
        };
        let trained = |sub: &str, jobs: usize| {
            let out = dir.join(sub).join("ens.toml");
            std::fs::create_dir_all(out.parent().unwrap()).unwrap();
            train_ensemble(&file, &tiny, &r, &out, None, false, jobs).unwrap()
        };
        let tensors = |p: &Path| {
            let mut t: Vec<(String, Vec<f64>)> =
                candle_core::safetensors::load(p, &candle_core::Device::Cpu)
                    .unwrap()
                    .into_iter()
                    .map(|(k, v)| {
                        let v = v.flatten_all().unwrap();
                        let v = v.to_dtype(candle_core::DType::F64).unwrap();
                        (k, v.to_vec1::<f64>().unwrap())
                    })
                    .collect();
            t.sort_by(|a, b| a.0.cmp(&b.0));
            t
        };
        let one_by_one = trained("one-by-one", 1);
        let side_by_side = trained("side-by-side", 2);
        assert_eq!(one_by_one.len(), 2);
        for (a, b) in one_by_one.iter().zip(&side_by_side) {
            assert_eq!(a.file_name(), b.file_name());
            assert_eq!(tensors(a), tensors(b), "{}", a.display());
        }
        assert_ne!(tensors(&one_by_one[0]), tensors(&one_by_one[1]));
        assert!(train_ensemble(&file, &tiny, &r, &dir.join("x.toml"), None, false, 0).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Rounds sort by number (10 after 9), other files are skipped, and a
    /// directory without rounds is an error naming it.
    #[test]
    fn saved_rounds_sort_numerically() {
        let dir = std::env::temp_dir().join(format!("saved-rounds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert!(
            saved_rounds(&dir)
                .unwrap_err()
                .to_string()
                .contains("no round-")
        );
        for name in [
            "round-10.safetensors",
            "round-9.safetensors",
            "round-2.safetensors",
            "round-9-manifest.json",
            "selection.json",
        ] {
            std::fs::write(dir.join(name), b"").unwrap();
        }
        let r: Vec<usize> = saved_rounds(&dir)
            .unwrap()
            .iter()
            .map(|(r, _)| *r)
            .collect();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(r, vec![2, 9, 10]);
    }

    fn report(successes: usize, lap: f64) -> EvalReport {
        EvalReport {
            track: "t".into(),
            policy: "p".into(),
            episodes: 10,
            successes,
            success_rate: successes as f64 / 10.0,
            lap_time_mean_s: (successes > 0).then_some(lap),
            lap_time_std_s: None,
            lap_times_s: Vec::new(),
            failures: Vec::new(),
            disturbances: Default::default(),
            gate_in_view_fraction: 0.0,
            min_gate_clearance_m: None,
            mean_min_gate_clearance_m: None,
            mean_gates_passed: 0.0,
            trajectories: Vec::new(),
        }
    }

    #[test]
    fn the_rule_ranks_clean_then_probes_then_lap() {
        let kept = report(10, 2.50);
        // More clean successes win whatever the probes.
        assert!(!keeps_over(&report(9, 2.40), 30, Some((&kept, 0))));
        assert!(keeps_over(&report(10, 2.60), 1, Some((&kept, 0))));
        // Equal clean successes: probes, then the lap; ties keep the earlier.
        assert!(!keeps_over(&report(10, 2.40), 5, Some((&kept, 6))));
        assert!(keeps_over(&report(10, 2.49), 6, Some((&kept, 6))));
        assert!(!keeps_over(&report(10, 2.50), 6, Some((&kept, 6))));
        assert!(keeps_over(&report(0, 9.0), 0, None));
    }

    /// Each shipped student's recipe file derives exactly the settings its
    /// model card recorded, and names the parents the card names.
    #[test]
    fn the_shipped_recipes_reproduce_their_cards() {
        let r = Registry::shipped().unwrap();
        let mut n = 0;
        let mut ensembles = 0;
        let mut first_members = std::collections::BTreeSet::new();
        for e in r.entries().iter().filter(|e| e.kind == ModelKind::Student) {
            // An ensemble: each member is its member recipe at its seed, and
            // the ensemble file lists exactly those members.
            let file = r.recipe(e);
            let members: Vec<(StudentRecipe, PathBuf)> = if EnsembleRecipe::is_ensemble_file(&file)
            {
                ensembles += 1;
                let ens = EnsembleRecipe::load(&file).unwrap();
                let mut expected = Vec::new();
                for g in ens.groups() {
                    let member_file = g.recipe_path(&file);
                    let base: StudentRecipe =
                        load(&member_file, &StudentOverrides::default()).unwrap();
                    for &seed in &g.seeds {
                        let p = ensemble_member_path(&r.weights(e), &member_file, base.seed, seed);
                        expected.push((
                            StudentRecipe {
                                seed,
                                ..base.clone()
                            },
                            p,
                        ));
                    }
                }
                let listed = crate::models::student_members(&r.weights(e)).unwrap();
                let paths: Vec<PathBuf> = expected.iter().map(|(_, p)| p.clone()).collect();
                assert_eq!(listed, paths, "{}: members", e.name);
                first_members.insert(paths[0].clone());
                expected
            } else {
                vec![(
                    load(&file, &StudentOverrides::default()).unwrap(),
                    r.weights(e),
                )]
            };
            for (recipe, weights) in members {
                let name = format!("{} ({})", e.name, weights.display());
                let s = setup(&recipe, &r).unwrap();
                let card = ModelCard::read(&weights).unwrap();
                let CardDetails::Student(d) = &card.details else {
                    panic!("{name}: not a student card")
                };
                assert_eq!(s.dagger, d.dagger, "{name}: dagger");
                assert_eq!(s.tcn, d.student, "{name}: tcn");
                assert_eq!(d.rounds_done, recipe.rounds.min(d.rounds_done), "{name}");
                assert_eq!(card.provenance.seed, recipe.seed, "{name}");
                let parent = |f: &str| r.resolve(card.parent(f, &weights).unwrap());
                assert_eq!(parent("teacher"), s.teacher_path, "{name}");
                assert_eq!(parent("encoder"), s.encoder_path, "{name}");
                // The probes the kept round was selected with.
                assert_eq!(card.probes.len(), s.probes.len(), "{name}: probes");
                for (p, c) in card.probes.iter().zip(&s.probes) {
                    assert_eq!(
                        p.disturbances.blue_boxes, c.distractors.blue_boxes,
                        "{name}"
                    );
                    assert_eq!(p.disturbances.hue_shift, c.render.hue_shift, "{name}");
                }
            }
            n += 1;
        }
        assert!(ensembles <= 9, "{ensembles} ensembles");
        // Per track the disturbances-seen student, and per ensemble (a
        // paper-protocol default, or one a track's default replaced) the
        // ensemble and, registered as a single student, its first member
        // (ensembles may share one).
        let singles: std::collections::BTreeSet<PathBuf> = r
            .entries()
            .iter()
            .filter(|e| e.kind == ModelKind::Student)
            .map(|e| r.weights(e))
            .collect();
        for m in &first_members {
            assert!(singles.contains(m), "{} is not registered", m.display());
        }
        assert_eq!(n, 3 + ensembles + first_members.len());
    }

    /// `select = augmented` probes the clean scene (no test disturbance)
    /// on augmented views, at start seeds neither the per-round evaluation
    /// nor the tables use.
    #[test]
    fn augmented_selection_probes_clean_scenes_at_held_out_seeds() {
        let r = Registry::shipped().unwrap();
        let over = StudentOverrides {
            select: Some(Select::Augmented),
            ..Default::default()
        };
        let recipe: StudentRecipe = load(
            Path::new(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../configs/recipes/student-circle-unseen.toml"
            )),
            &over,
        )
        .unwrap();
        let s = setup(&recipe, &r).unwrap();
        assert!(s.augmented_probes);
        assert_eq!(s.probes.len(), 3);
        let mut seeds: Vec<u64> = s.probes.iter().map(|p| p.seed).collect();
        seeds.dedup();
        assert_eq!(seeds.len(), 3);
        for p in &s.probes {
            assert!(p.seed >= 2000 && p.seed != s.eval.seed, "{}", p.seed);
            assert_eq!(p.distractors.blue_boxes + p.distractors.random_objects, 0);
            assert_eq!(p.render.hue_shift, 0.0);
            assert_eq!(p.render.brightness, s.eval.render.brightness);
            assert_eq!(p.env.disturbances.state_noise_std, 0.0);
        }
        // A recipe that keeps its round by clean laps flies no probe.
        let clean = setup(
            &load(
                Path::new(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/../../configs/recipes/student-figure8-unseen.toml"
                )),
                &StudentOverrides::default(),
            )
            .unwrap(),
            &r,
        )
        .unwrap();
        assert!(!clean.augmented_probes && clean.probes.is_empty());
    }

    #[test]
    fn embedding_mix_flags_reach_the_dagger_config() {
        let r = Registry::shipped().unwrap();
        let file = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/recipes/student-figure8-unseen.toml"
        ));
        let off = setup(&load(file, &StudentOverrides::default()).unwrap(), &r).unwrap();
        assert_eq!(off.dagger.embedding_mix, EmbeddingMix::default());
        let over = StudentOverrides {
            embedding_mix: Some(1.0),
            embedding_mix_weight: Some(0.3),
            ..Default::default()
        };
        let on = setup(&load(file, &over).unwrap(), &r).unwrap();
        assert_eq!(on.dagger.embedding_mix.prob, 1.0);
        assert_eq!(on.dagger.embedding_mix.max_weight, 0.3);
        assert_eq!(
            on.dagger.embedding_mix.period_share,
            EmbeddingMix::default().period_share
        );
        let bad = StudentOverrides {
            embedding_mix: Some(1.5),
            ..Default::default()
        };
        let e = load::<StudentRecipe, _>(file, &bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("embedding_mix"), "{e}");
    }
}
