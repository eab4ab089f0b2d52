//! The main job: fly the shipped policy through the evaluation protocol.
//!
//! `cargo run --release --example race [-- --track circle|figure8|splits] [--policy student|teacher|baseline] [--weights path.safetensors] [--episodes 10] [--seed 0] [--brightness 1] [--hue 0] [--blue-boxes 0] [--random-objects 0] [--distractor-seed 0] [--state-noise 0] [--drift 0] [--time-limit S] [--no-gif]`
//!
//! By default flies the shipped vision student
//! (`models/student-<track>.safetensors` with the frozen encoder its
//! manifest names, `models/encoder.safetensors` by default): the camera is
//! rendered for every env at every control step, embedded, and the TCN acts
//! on the history of embeddings and partial state (no position, no gates).
//! When no student is shipped for the track it says so and flies the
//! teacher. `--policy teacher` flies the state-based teacher the shipped
//! student was distilled from (its manifest names it;
//! `models/teacher-<track>.safetensors` without one), `--policy baseline` the
//! non-learned gate-to-gate controller. `--weights` flies another student
//! or teacher checkpoint than the shipped one. Runs the paper's protocol (10
//! episodes, ±0.1 m start jitter), prints the markdown table, writes
//! `results/race-<track>.json`, `results/race-<track>.png` (top and side
//! views with the gates) and `results/race-<track>.gif` (one flight: the
//! first-person camera beside a top view), and, when
//! `results/time-optimal-<track>.json` exists (the `time_optimal`
//! example), the lap's ratio to the minimum-time lap. Episodes end after
//! `--time-limit` seconds (default 60 s, or 0.5 s per metre of the
//! gate-to-gate path on tracks over 120 m). A few seconds after the build.
//!
//! The disturbances of the paper's Tables II and III and of its drift
//! figure are settings of the same run: `--brightness B` scales and
//! `--hue H` shifts the images (`gate_render::RenderSettings`),
//! `--blue-boxes N` / `--random-objects N` add distractors placed with
//! `--distractor-seed` (`gate_render::DistractorConfig`; `reproduce` uses
//! seed 0), `--state-noise S` adds Gaussian noise of std S to the sensed
//! state and `--drift D` lets the teacher's position drift at D m/s
//! (`race_env::Disturbances`). The GIF shows the first episode under the
//! same disturbances: e.g. `race -- --track splits --blue-boxes 60` shows
//! what the student sees in the hardest cell of Table II.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use anyhow::{Context, Result, bail};
use gate_render::{Renderer, RendererConfig};
use policy_tcn::MlpActorCritic;
use race_env::{BaselinePolicy, EvalConfig, Policy, Track, evaluate_with_renderer};
use race_pipeline::cli::Flags;
use race_pipeline::flight::{flight_gif, record_flight};
use race_pipeline::manifest::renderer_label;
use race_pipeline::models::{
    shipped_student, shipped_student_path, shipped_teacher_path, student_from, teacher_of,
    training_exposure,
};
use race_pipeline::plot::report_outputs;

fn main() -> Result<()> {
    let flags = Flags::parse(&[
        "track",
        "policy",
        "weights",
        "episodes",
        "seed",
        "brightness",
        "hue",
        "blue-boxes",
        "random-objects",
        "distractor-seed",
        "state-noise",
        "drift",
        "time-limit",
        "no-gif",
    ])?;
    let track = Track::load(flags.get("track").unwrap_or("circle"))?;
    let mut cfg = EvalConfig::for_track(track.clone());
    cfg.episodes = flags.parse_or("episodes", 10usize)?;
    cfg.seed = flags.parse_or("seed", 0u64)?;
    cfg.render.brightness = flags.parse_or("brightness", 1.0f32)?;
    cfg.render.hue_shift = flags.parse_or("hue", 0.0f32)?;
    cfg.distractors.blue_boxes = flags.parse_or("blue-boxes", 0usize)?;
    cfg.distractors.random_objects = flags.parse_or("random-objects", 0usize)?;
    cfg.distractors.seed = flags.parse_or("distractor-seed", 0u64)?;
    cfg.env.disturbances.state_noise_std = flags.parse_or("state-noise", 0.0f32)?;
    cfg.env.disturbances.position_drift_m_s = flags.parse_or("drift", 0.0f32)?;
    // 60 s, longer on long tracks (`Track::eval_time_limit_s`).
    cfg.env.max_episode_s = flags.parse_or("time-limit", track.eval_time_limit_s())?;
    cfg.record_trajectories = true;
    let which = flags.get("policy").unwrap_or("student");
    let custom = flags.get("weights").map(String::from);
    let student_path = match (which, &custom) {
        ("student", Some(p)) => p.clone(),
        _ => shipped_student_path(&track),
    };
    // The teacher: `--weights`, else the one the student's manifest names,
    // else (no student shipped for this track) `models/teacher-<track>`.
    let weights = match (which, &custom) {
        ("teacher", Some(p)) => p.clone(),
        _ if std::path::Path::new(&student_path).exists() => teacher_of(&student_path)?,
        _ => shipped_teacher_path(&track),
    };
    let baseline = || BaselinePolicy::new(&track, &cfg.env.airframe, Default::default());
    let teacher = || -> Result<Box<dyn Policy>> {
        if custom.is_some() || std::path::Path::new(&weights).exists() {
            println!("policy: teacher from {weights}");
            Ok(Box::new(
                MlpActorCritic::load(&weights).with_context(|| format!("loading {weights}"))?,
            ))
        } else {
            println!(
                "no trained teacher shipped for `{}` ({weights} missing): flying the baseline controller",
                track.name
            );
            Ok(Box::new(baseline()?))
        }
    };
    // `--weights`, else the shipped student (`None`: none shipped).
    let student = || match &custom {
        Some(p) => student_from(p).map(Some),
        None => shipped_student(&track),
    };
    let mut policy: Box<dyn Policy> = match which {
        "student" => match student()? {
            Some((s, what)) => {
                println!("policy: {what}");
                println!("trained with: {}", training_exposure(&student_path));
                Box::new(s)
            }
            None => {
                println!(
                    "no vision student shipped for `{}`: flying the teacher",
                    track.name
                );
                teacher()?
            }
        },
        "teacher" => teacher()?,
        "baseline" => Box::new(baseline()?),
        other => bail!("unknown --policy `{other}` (student, teacher or baseline)"),
    };
    let mut renderer = Renderer::new(RendererConfig::default())?;
    println!("renderer: {}", renderer_label(&renderer));
    let mut report = evaluate_with_renderer(policy.as_mut(), &cfg, Some(&mut renderer))?;
    report_outputs(
        &track,
        &mut report,
        &format!("results/race-{}.png", track.name),
        &format!("results/race-{}.json", track.name),
    )?;
    println!(
        "next gate in view {:.0} % of steps",
        100.0 * report.gate_in_view_fraction
    );
    let optimal = format!("results/time-optimal-{}.json", track.name);
    if let (Some(lap), Ok(text)) = (report.lap_time_mean_s, std::fs::read_to_string(&optimal)) {
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("reading {optimal}"))?;
        if let Some(t) = v["lap_time_s"].as_f64() {
            println!(
                "lap {lap:.3} s = {:.3} x the minimum-time lap ({t:.3} s, {optimal})",
                lap / t
            );
        }
    }
    if !flags.has("no-gif") {
        let steps = (cfg.env.max_episode_s.min(20.0) / cfg.env.dt_s) as usize;
        let flight = record_flight(policy.as_mut(), &cfg, &mut renderer, steps)?;
        let gif = format!("results/race-{}.gif", track.name);
        flight_gif(&gif, &track, &flight, 3, cfg.env.dt_s)?;
        println!(
            "wrote {gif} ({} control steps, {})",
            flight.frames.len(),
            flight.end
        );
    }
    Ok(())
}
