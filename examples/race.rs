//! The main job: fly the shipped policy through the evaluation protocol.
//!
//! `cargo run --release --example race [-- --track circle|figure8|splits] [--policy teacher|baseline] [--episodes 10] [--seed 0]`
//!
//! Loads `models/teacher-<track>.safetensors` (trained by `train_teacher`,
//! shipped with the repository) and runs the paper's protocol (10 episodes,
//! ±0.1 m start jitter). `--policy baseline` flies the non-learned
//! gate-to-gate controller instead; when no teacher is shipped for the track
//! the example says so and flies the baseline. Prints the markdown table,
//! writes `results/race-<track>.json` and `results/race-<track>.png` (top
//! and side views of the trajectories with the gates). About a second after
//! the build.

#[global_allocator]
static GLOBAL: vision_racing::ExampleAllocator = mimalloc::MiMalloc;

use anyhow::{Result, bail};
use policy_tcn::MlpActorCritic;
use race_env::{BaselinePolicy, EvalConfig, Policy, Track, evaluate};
use vision_racing::cli::Flags;
use vision_racing::plot::report_outputs;

fn main() -> Result<()> {
    let flags = Flags::parse(&["track", "policy", "episodes", "seed"])?;
    let track = Track::load(flags.get("track").unwrap_or("circle"))?;
    let mut cfg = EvalConfig::for_track(track.clone());
    cfg.episodes = flags.parse_or("episodes", 10usize)?;
    cfg.seed = flags.parse_or("seed", 0u64)?;
    cfg.record_trajectories = true;
    let which = flags.get("policy").unwrap_or("teacher");
    let weights = format!("models/teacher-{}.safetensors", track.name);
    let mut policy: Box<dyn Policy> = match which {
        "teacher" if std::path::Path::new(&weights).exists() => {
            println!("policy: teacher from {weights}");
            Box::new(MlpActorCritic::load(&weights)?)
        }
        "teacher" => {
            println!(
                "no trained teacher shipped for `{}` ({weights} missing): flying the baseline controller",
                track.name
            );
            Box::new(BaselinePolicy::new(
                &track,
                &cfg.env.airframe,
                Default::default(),
            )?)
        }
        "baseline" => Box::new(BaselinePolicy::new(
            &track,
            &cfg.env.airframe,
            Default::default(),
        )?),
        other => bail!("unknown --policy `{other}` (teacher or baseline)"),
    };
    let mut report = evaluate(policy.as_mut(), &cfg)?;
    report_outputs(
        &track,
        &mut report,
        &format!("results/race-{}.png", track.name),
        &format!("results/race-{}.json", track.name),
    )
}
