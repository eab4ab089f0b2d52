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
use glam::Vec3;
use policy_tcn::MlpActorCritic;
use race_env::{BaselinePolicy, EvalConfig, EvalReport, Policy, Track, evaluate};
use vision_racing::cli::Flags;
use vision_racing::manifest::write_json;
use vision_racing::plot::{GateDraw, trajectories_png};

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
    println!(
        "{}\n{}",
        EvalReport::markdown_header(),
        report.markdown_row()
    );
    for f in &report.failures {
        println!(
            "  episode {}: {} (target gate {}, t = {:.2} s)",
            f.episode, f.reason, f.gate_index, f.time_s
        );
    }
    let gates: Vec<GateDraw> = track
        .gates
        .iter()
        .map(|g| GateDraw {
            center: g.position_m,
            axis: (g.pose().rotation * Vec3::X).to_array(),
            half_width: 0.5 * g.opening_m + g.frame_width_m,
        })
        .collect();
    let png = format!("results/race-{}.png", track.name);
    trajectories_png(
        &png,
        &format!("{} on {}", report.policy, track.name),
        &gates,
        &report.trajectories,
        track.world_box.min_m,
        track.world_box.max_m,
    )?;
    report.trajectories.clear();
    let json = format!("results/race-{}.json", track.name);
    write_json(&json, &report)?;
    println!("wrote {json}, {png}");
    Ok(())
}
