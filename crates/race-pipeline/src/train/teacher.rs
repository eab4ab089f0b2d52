//! PPO training of the state-based teacher from a [`TeacherRecipe`].
//!
//! Trains `policy_tcn::MlpActorCritic` (43 → 128 → 128 → 4, ReLU) with the
//! progress + perception-aware reward (the paper's teacher). Every
//! `eval_every` iterations it runs the evaluation protocol (10 episodes,
//! ±0.1 m start jitter, the training's collision margin) and keeps the best
//! checkpoint ([`EvalReport::better_than`]: success first, then lap time;
//! gates passed while no lap succeeds), weights and [`ModelCard`] in one
//! file written as one unit.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use policy_tcn::{MlpActorCritic, MlpConfig};
use ppo::{Control, Ppo, PpoConfig};
use race_env::{BaselinePolicy, EnvConfig, EvalConfig, EvalReport, RaceVecEnv, Track, evaluate};

use crate::card::{
    CardDetails, CardRecipe, ModelCard, ModelKind, Parents, Provenance, TeacherDetails,
};
use crate::recipe::{Progress, TeacherRecipe};
use crate::registry::Registry;

/// Everything a teacher run is built from, derived from its recipe.
pub struct TeacherSetup {
    /// The track.
    pub track: Track,
    /// The training env.
    pub env: EnvConfig,
    /// The checkpoint evaluation.
    pub eval: EvalConfig,
    /// PPO's settings.
    pub ppo: PpoConfig,
    /// The network's configuration.
    pub model_config: MlpConfig,
    /// The checkpoint `init` names, resolved (fine-tuning).
    pub init: Option<PathBuf>,
}

/// Derives the training env, evaluation, PPO and network settings of
/// `recipe` (the one place they are derived, for training and for the
/// test that the shipped recipes reproduce their model cards).
pub fn setup(recipe: &TeacherRecipe, registry: &Registry) -> Result<TeacherSetup> {
    let track = Track::load(&recipe.track)?;
    let mut env = EnvConfig::for_track(track.clone());
    env.init.along_track_prob = recipe.along_track_prob;
    env.init.after_gate_prob = recipe.after_gate_prob;
    env.collision_margin_m = recipe.collision_margin;
    // 10 s, longer on long tracks (`Track::train_episode_s`).
    env.max_episode_s = recipe.episode_s.unwrap_or(track.train_episode_s());
    // In training, crossing the target gate's plane anywhere outside its
    // frame ends the episode: overshooting a gate must cost the crash
    // penalty, or PPO learns to hover past it (evaluation keeps 4 m).
    env.miss_margin_m = 1000.0;
    env.reward.perception = recipe.perception_weight;
    if let Some(k) = recipe.perception_velocity {
        env.reward.perception_velocity = k;
    }
    if let Some(b) = recipe.perception_progress {
        env.reward.perception_progress = b;
    }
    env.reward.progress_mode = recipe.progress.into();
    if recipe.progress == Progress::Reference {
        let plan = crate::optimal::plan_of(&track)?;
        env.reference_path_m = crate::optimal::reference_path(&plan, 0.2);
    }

    let init = recipe.init.as_deref().map(|r| registry.resolve(r));
    let model_config = match &init {
        Some(p) => crate::models::load_teacher(p)?.config().clone(),
        None => {
            // Start from the hover action, so the untrained policy does not
            // shoot into the ceiling (action 0 is mid-range thrust, about
            // 2.3 g), with small thrust noise (σ = 0.15, ≈ 3.4 m/s²): hover
            // sits near the bottom of the thrust range, so wide noise
            // clipped at −1 would bias the mean thrust upward.
            let hover = RaceVecEnv::new(env.clone(), 1, 0)?
                .action_mapping()
                .to_action(quad_dynamics::GRAVITY_M_S2 as f32, [0.0; 3]);
            MlpConfig {
                init_action_bias: Some(hover.to_vec()),
                init_log_std_per_dim: Some(vec![
                    0.15f32.ln(),
                    0.3f32.ln(),
                    0.3f32.ln(),
                    0.3f32.ln(),
                ]),
                init_seed: recipe.seed,
                ..Default::default()
            }
        }
    };
    let ppo = PpoConfig {
        rollout_steps: recipe.rollout_steps,
        minibatch: recipe.minibatch,
        epochs: recipe.epochs,
        lr: recipe.lr,
        grad_shards: recipe.grad_shards.unwrap_or(1),
        ..Default::default()
    };
    let mut eval = EvalConfig::for_track(track.clone());
    eval.env.reward = env.reward;
    eval.env.reference_path_m = env.reference_path_m.clone();
    eval.env.collision_margin_m = env.collision_margin_m;
    eval.seed = recipe.seed + 1000;
    eval.env.max_episode_s = recipe.time_limit.unwrap_or(track.eval_time_limit_s());
    Ok(TeacherSetup {
        track,
        env,
        eval,
        ppo,
        model_config,
        init,
    })
}

/// What a teacher run produced.
pub struct TeacherOutcome {
    /// The best checkpoint's evaluation (`None`: no evaluation ran).
    pub best: Option<EvalReport>,
    /// Env steps at the best checkpoint.
    pub best_at_env_steps: u64,
    /// Env steps run.
    pub env_steps: u64,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// The baseline controller's lap (for comparison).
    pub baseline_lap_time_s: Option<f64>,
    /// Whether `patience` stopped the run early.
    pub stopped_early: bool,
}

/// Trains a teacher from `recipe`, keeping the best checkpoint at `out`
/// (weights + card) and logging every iteration to `csv`.
pub fn train(
    recipe: &TeacherRecipe,
    registry: &Registry,
    out: &Path,
    csv: &Path,
) -> Result<TeacherOutcome> {
    let s = setup(recipe, registry)?;
    let mut env = RaceVecEnv::new(s.env.clone(), recipe.envs, recipe.seed)?;
    let model = match &s.init {
        Some(p) => crate::models::load_teacher(p)?,
        None => MlpActorCritic::new(s.model_config.clone())?,
    };
    let mut ppo = Ppo::new(model, s.ppo, recipe.seed)?;
    let eval_cfg = s.eval.clone();
    let mut baseline = BaselinePolicy::new(&s.track, &eval_cfg.env.airframe, Default::default())?;
    // The baseline's lap without the margin (it flies close to the frames).
    let mut base_cfg = eval_cfg.clone();
    base_cfg.env.collision_margin_m = 0.0;
    let baseline_lap = evaluate(&mut baseline, &base_cfg)?.lap_time_mean_s;
    println!(
        "track {}: baseline lap {:?} s; training {} steps on {} envs (perception weight {})",
        s.track.name, baseline_lap, recipe.steps, recipe.envs, recipe.perception_weight
    );
    let mut log = super::create_log(csv)?;
    let bar = ProgressBar::new(recipe.steps);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps {msg}")?
            .progress_chars("=> "),
    );
    let t0 = Instant::now();
    let mut best: Option<EvalReport> = None;
    let (mut best_steps, mut last_steps, mut since_best) = (0u64, 0u64, 0usize);
    let mut stopped_early = false;
    let command = crate::manifest::command_line();
    ppo.train(&mut env, recipe.steps, Some(&mut log), |it, model| {
        bar.set_position(it.env_steps);
        last_steps = it.env_steps;
        let mut msg = format!(
            "ret {:.1} succ {:.2} lap {:.2} kl {:.3} {:.0} sps",
            it.mean_return,
            it.summary("success_rate"),
            it.summary("lap_time_s"),
            it.approx_kl,
            it.env_steps_per_s
        );
        if (it.iteration + 1) % recipe.eval_every == 0 {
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
                    let p = f.position_m;
                    format!(
                        "{}@g{}({:.1},{:.1},{:.1})",
                        f.reason, f.gate_index, p[0], p[1], p[2]
                    )
                })
                .collect();
            if report.better_than(best.as_ref()) {
                best_steps = it.env_steps;
                let card = ModelCard {
                    schema_version: crate::card::CARD_SCHEMA_VERSION,
                    kind: ModelKind::Teacher,
                    track: Some(s.track.name.clone()),
                    parents: Parents {
                        init: recipe.init.clone(),
                        ..Default::default()
                    },
                    recipe: Some(CardRecipe::Teacher(recipe.clone())),
                    provenance: Provenance {
                        command: command.clone(),
                        seed: recipe.seed,
                        git_revision: crate::manifest::git_revision(),
                        renderer: None,
                        wall_time_s: t0.elapsed().as_secs_f64(),
                    },
                    evaluation: Some(report.clone()),
                    probes: Vec::new(),
                    details: CardDetails::Teacher(TeacherDetails {
                        env_steps: it.env_steps,
                        best_at_env_steps: best_steps,
                        ppo: s.ppo,
                        model: s.model_config.clone(),
                        env: s.env.clone(),
                        baseline_lap_time_s: baseline_lap,
                    }),
                };
                // Weights, configuration and card in one file, written as one unit.
                model
                    .save_with_card(out, Some(&card.to_json()))
                    .map_err(ppo::PpoError::model)?;
                best = Some(report);
                since_best = 0;
            } else {
                since_best += 1;
            }
            let line = format!(
                "{:>9} steps {:>5.0} s: {msg} {}",
                it.env_steps,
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
        if recipe.patience > 0 && converged && since_best >= recipe.patience {
            stopped_early = true;
            return Ok(Control::Stop);
        }
        Ok(Control::Continue)
    })?;
    bar.finish();
    Ok(TeacherOutcome {
        best,
        best_at_env_steps: best_steps,
        env_steps: last_steps,
        wall_time_s: t0.elapsed().as_secs_f64(),
        baseline_lap_time_s: baseline_lap,
        stopped_early,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recipe::{TeacherOverrides, load};

    /// Each shipped teacher's recipe file derives exactly the settings its
    /// model card recorded (the equality, not a re-training).
    #[test]
    fn the_shipped_recipes_reproduce_their_cards() {
        let r = Registry::shipped().unwrap();
        let mut n = 0;
        for e in r.entries().iter().filter(|e| e.kind == ModelKind::Teacher) {
            let recipe: TeacherRecipe = load(&r.recipe(e), &TeacherOverrides::default()).unwrap();
            let s = setup(&recipe, &r).unwrap();
            let card = ModelCard::read(r.weights(e)).unwrap();
            let CardDetails::Teacher(d) = &card.details else {
                panic!("{}: not a teacher card", e.name)
            };
            assert_eq!(s.env, d.env, "{}: env", e.name);
            assert_eq!(s.ppo, d.ppo, "{}: ppo", e.name);
            assert_eq!(s.model_config, d.model, "{}: model", e.name);
            assert_eq!(card.provenance.seed, recipe.seed, "{}", e.name);
            assert_eq!(
                card.parents.init.as_deref().map(|p| r.resolve(p)),
                s.init,
                "{}: init",
                e.name
            );
            // The evaluation the checkpoint was selected with.
            let ev = card.evaluation.as_ref().unwrap();
            assert_eq!(ev.episodes, s.eval.episodes, "{}", e.name);
            n += 1;
        }
        assert_eq!(n, 9);
    }
}
