//! Which distractors of a Table II cell's placements move the vision
//! student, and whether taking them out of the room brings its success
//! back.
//!
//! `cargo run --release --example box_attribution [-- --track splits] [--weights PATH] [--blue-boxes 60 | --random-objects N] [--placements 8 | --placement K] [--seed S] [--window-s 0.2] [--remove 1,3,5,10] [--random-draws 3] [--flight-env-seed E]`
//!
//! Places the distractors as the tables' run `K` places them (seed
//! `race_pipeline::tables::placement_seed(S, K)`, env seeds of run `K`)
//! and splits the deviation of the student's action over the first
//! `--window-s` of its clean flights among them
//! (`race_pipeline::attribution`): per distractor, the deviation with it
//! alone and with all but it, the share of the start view it changes and
//! its distance there from the first gate's opening. Then flies the run's
//! episodes again with the `k` distractors of largest effect taken out
//! (by drop when left out and by deviation alone) and, as the control,
//! `k` drawn at random. `--flight-env-seed E` flies the removal flights
//! of run `K` from env seed `E + 10 K` instead, episodes the attribution
//! was not measured on. Every placement of the cell (`--placements`, the
//! tables' 8) or one (`--placement`). Writes per placement
//! `box_attribution-<track>-<cell>-p<K>[-flights<E>].json` and a PNG of
//! the start view (clean, whole placement, top 3 and top 10 by drop taken
//! out); for the cell, the pooled removal flights as `.json` and `.md`
//! and a scatter PNG of every distractor's effect against where it sits
//! in the image. Beside the action's attribution, the encoder's at the
//! start view (`race_pipeline::attribution::embedding_effects`): per
//! distractor, how much closer the embedding comes to the clean view's
//! without it and which detections (score ≥ `--min-score`) it alone
//! accounts for; per placement and pooled, how well the two rankings
//! agree. About a minute per placement.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use gate_render::{DistractorConfig, ImageBatch, RenderSettings, Renderer, RendererConfig};
use race_env::{EvalConfig, RaceVecEnv, Track};
use race_pipeline::attribution::{
    Attribution, DistractorEffect, EmbeddingAttribution, PooledRemoval, RemovalFlight, RemovalRule,
    attribute, embedding_effects, pool, removal_flights, with_distractors_at,
};
use race_pipeline::models::{
    LoadedStudent, student_from, student_path_or_shipped, teacher_model_of,
};
use race_pipeline::occlusion::spearman;
use race_pipeline::plot::{Panel, Series, scatter_grid};
use race_pipeline::registry::Registry;
use serde::Serialize;

/// Split a placement's effect on the student among its distractors.
#[derive(Parser)]
struct Cli {
    /// Track: circle, figure8, splits, or a track TOML file.
    #[arg(long, default_value = "splits")]
    track: String,
    /// A student checkpoint or ensemble file instead of the shipped one.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Blue boxes in the placement.
    #[arg(long, default_value_t = 60)]
    blue_boxes: usize,
    /// Random objects in the placement instead of blue boxes.
    #[arg(long)]
    random_objects: Option<usize>,
    /// Placements of the cell, the tables' runs 0, 1, … (`reproduce --placements`).
    #[arg(long, default_value_t = 8)]
    placements: u64,
    /// Only this run of the tables instead of all of them.
    #[arg(long)]
    placement: Option<u64>,
    /// First env seed and placement offset (`reproduce --seed`; by default the
    /// selection draw 0, not the held-out tables' draw).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Episodes (`reproduce`'s 10 per run).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Window from the start over which the deviations are averaged (s).
    #[arg(long, default_value_t = 0.2)]
    window_s: f64,
    /// How many distractors the removal flights take out.
    #[arg(long, value_delimiter = ',', default_value = "1,3,5,10")]
    remove: Vec<usize>,
    /// Env seed of the removal flights of run 0 (run `K`: this + `K` ·
    /// episodes; default: the runs' own, the episodes the attribution was
    /// measured on); another seed checks the ranking on other episodes.
    #[arg(long)]
    flight_env_seed: Option<u64>,
    /// Random draws of the control per count.
    #[arg(long, default_value_t = 3)]
    random_draws: usize,
    /// Score from which the encoder's detections count.
    #[arg(long, default_value_t = 0.5)]
    min_score: f32,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out_dir: PathBuf,
}

#[derive(Serialize)]
struct PlacementOutput {
    placement: u64,
    distractor_seed: u64,
    env_seed: u64,
    flight_env_seed: u64,
    /// Successes of the removal flights' episodes without any distractor.
    clean_successes: usize,
    attribution: Attribution,
    /// The encoder's side at the start view.
    embedding: EmbeddingAttribution,
    /// The encoder against the action, over the distractors in view.
    agreement: Agreement,
    flights: Vec<RemovalFlight>,
}

/// How the encoder's attribution agrees with the action's, over the
/// distractors in the start view.
#[derive(Clone, Debug, Serialize)]
struct Agreement {
    /// Distractors in view.
    in_view: usize,
    /// Rank correlation of the two drops (`None` if undefined).
    spearman_drops: Option<f64>,
    /// Of the action's top 3 by drop, how many are among the encoder's top 3.
    top3_shared: usize,
    /// The encoder's rank (0 = largest drop, among those in view) of each
    /// of the action's top 3.
    top3_embedding_ranks: Vec<usize>,
    /// Of the action's top 3, how many alone add a detection.
    top3_adding_detections: usize,
    /// Of all in view, how many alone add a detection.
    in_view_adding_detections: usize,
}

fn agreement(a: &Attribution, e: &EmbeddingAttribution) -> Agreement {
    let in_view: Vec<usize> = (0..a.effects.len())
        .filter(|&j| a.effects[j].image_share > 0.0)
        .collect();
    let action_drop = |j: usize| a.effects[j].drop_without(a.all) as f64;
    let emb_drop = |j: usize| e.effects[j].drop as f64;
    let rank_by = |key: &dyn Fn(usize) -> f64| {
        let mut v = in_view.clone();
        v.sort_by(|&x, &y| key(y).total_cmp(&key(x)));
        v
    };
    let by_action = rank_by(&action_drop);
    let by_emb = rank_by(&emb_drop);
    let top3: Vec<usize> = by_action.iter().take(3).copied().collect();
    Agreement {
        in_view: in_view.len(),
        spearman_drops: spearman(
            &in_view.iter().map(|&j| action_drop(j)).collect::<Vec<_>>(),
            &in_view.iter().map(|&j| emb_drop(j)).collect::<Vec<_>>(),
        ),
        top3_shared: top3
            .iter()
            .filter(|j| by_emb[..3.min(by_emb.len())].contains(j))
            .count(),
        top3_embedding_ranks: top3
            .iter()
            .map(|j| by_emb.iter().position(|x| x == j).unwrap_or(usize::MAX))
            .collect(),
        top3_adding_detections: top3
            .iter()
            .filter(|&&j| e.effects[j].added_detections > 0)
            .count(),
        in_view_adding_detections: in_view
            .iter()
            .filter(|&&j| e.effects[j].added_detections > 0)
            .count(),
    }
}

#[derive(Serialize)]
struct CellOutput {
    command: String,
    track: String,
    student: String,
    cell: String,
    window_steps: usize,
    placements: Vec<u64>,
    pooled: Vec<PooledRemoval>,
}

/// What every placement shares.
struct Setup {
    track: Track,
    cell: String,
    blue: usize,
    objects: usize,
    window: usize,
    stem: String,
}

fn rule_name(rule: RemovalRule) -> &'static str {
    match rule {
        RemovalRule::LargestDrop => "largest drop when left out",
        RemovalRule::LargestAlone => "largest alone",
        RemovalRule::Random => "at random",
    }
}

#[allow(clippy::too_many_arguments)]
fn run_placement(
    cli: &Cli,
    setup: &Setup,
    k: u64,
    student: &mut LoadedStudent,
    shadow: &mut LoadedStudent,
    teacher: &mut dyn race_env::Policy,
    encoder: &byol_encoder::Encoder,
    r_clean: &mut Renderer,
    r_dist: &mut Renderer,
) -> Result<PlacementOutput> {
    let mut eval = EvalConfig::for_track(setup.track.clone());
    eval.episodes = cli.episodes;
    eval.seed = cli.seed + k * cli.episodes as u64;
    let distractor_seed = race_pipeline::tables::placement_seed(cli.seed, k);
    let placement = DistractorConfig {
        blue_boxes: setup.blue,
        random_objects: setup.objects,
        seed: distractor_seed,
    };
    placement.validate()?;
    let scene = setup.track.scene().with_distractors(&placement);
    eval.env.camera = student.student.camera();
    let camera = eval.env.camera;
    // The first episode's start pose, as the flights start it.
    let mut start_cfg = eval.env.clone();
    start_cfg.init.along_track_prob = 0.0;
    start_cfg.init.after_gate_prob = 0.0;
    let start = RaceVecEnv::new(start_cfg, eval.episodes, eval.seed)?.body_poses()[0];
    let attribution = attribute(
        &mut student.student,
        &mut shadow.student,
        teacher,
        &eval,
        &scene,
        &camera,
        &start,
        r_clean,
        r_dist,
        setup.window,
    )?;
    println!(
        "placement {k} (seed {distractor_seed}): mean deviation over the window {:.4}; largest drops when left out:",
        attribution.all
    );
    println!(
        "| distractor | share of the start view | from gate 0 (px) | distance (m) | alone | all but it | drop |"
    );
    println!("|---|---|---|---|---|---|---|");
    for &j in attribution.by_drop().iter().take(5) {
        let e = &attribution.effects[j];
        println!(
            "| {j} | {:.1} % | {} | {:.1} | {:.4} | {:.4} | {:.4} |",
            100.0 * e.image_share,
            e.gate_distance_px.map_or("–".into(), |d| format!("{d:.1}")),
            e.distance_m,
            e.alone,
            e.left_out,
            e.drop_without(attribution.all)
        );
    }
    let embedding = embedding_effects(
        encoder,
        &scene,
        &start,
        r_dist,
        cli.min_score,
        &byol_encoder::DetectionConfig::default(),
    )?;
    let agree = agreement(&attribution, &embedding);
    println!(
        "  encoder at the start view: |z - z_clean| {:.3} ({:.3} standardised with the clean view's statistics), detections {} clean / {} placed ({} so standardised); {} in view, {} alone add a detection; Spearman(action drop, embedding drop) {}; action's top 3: embedding ranks {:?}, {} adding a detection",
        embedding.all,
        embedding.all_clean_stats,
        embedding.detections_clean,
        embedding.detections_all,
        embedding.detections_all_clean_stats,
        agree.in_view,
        agree.in_view_adding_detections,
        agree
            .spearman_drops
            .map_or("–".into(), |r| format!("{r:.2}")),
        agree.top3_embedding_ranks,
        agree.top3_adding_detections
    );
    let mut flight_eval = eval.clone();
    if let Some(s) = cli.flight_env_seed {
        flight_eval.seed = s + k * cli.episodes as u64;
    }
    let flights = removal_flights(
        &mut student.student,
        &flight_eval,
        &scene,
        &attribution,
        &cli.remove,
        cli.random_draws,
        distractor_seed,
        r_clean,
    )?;
    let mut clean_eval = flight_eval.clone();
    clean_eval.distractors = DistractorConfig::default();
    let clean = race_env::evaluate_with_renderer(&mut student.student, &clean_eval, Some(r_clean))?;
    let line: Vec<String> = flights
        .iter()
        .map(|f| format!("{} {}: {}", f.removed.len(), rule_name(f.rule), f.successes))
        .collect();
    println!(
        "  successes of {}: none {}; {}",
        flight_eval.episodes,
        clean.successes,
        line.join(", ")
    );
    // The start views: clean, whole placement, top 3 and top 10 taken out.
    let by_drop = attribution.by_drop();
    let mut views = Vec::new();
    for s in [
        with_distractors_at(&scene, &[], true)?,
        scene.clone(),
        with_distractors_at(&scene, &by_drop[..3.min(by_drop.len())], false)?,
        with_distractors_at(&scene, &by_drop[..10.min(by_drop.len())], false)?,
    ] {
        r_dist.set_scene(&s)?;
        views.extend(r_dist.render(&[start], &RenderSettings::default())?.data);
    }
    let (w, h) = (camera.width as usize, camera.height as usize);
    let batch = ImageBatch::from_raw(4, h, w, views)?;
    let stem = format!("{}-p{k}{}", setup.stem, flights_suffix(cli));
    batch.upscaled(3).save_grid_png(
        &[0, 1, 2, 3],
        4,
        cli.out_dir.join(format!("{stem}-views.png")),
    )?;
    let out = PlacementOutput {
        placement: k,
        distractor_seed,
        env_seed: eval.seed,
        flight_env_seed: flight_eval.seed,
        clean_successes: clean.successes,
        attribution,
        embedding,
        agreement: agree,
        flights,
    };
    std::fs::write(
        cli.out_dir.join(format!("{stem}.json")),
        serde_json::to_string_pretty(&out)?,
    )?;
    Ok(out)
}

fn flights_suffix(cli: &Cli) -> String {
    cli.flight_env_seed
        .map_or(String::new(), |s| format!("-flights{s}"))
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let registry = Registry::shipped()?;
    let track = Track::load(&cli.track)?;
    let spath = student_path_or_shipped(&registry, cli.weights.as_deref(), &track.name)?;
    let (blue, objects, cell) =
        race_pipeline::cli::distractor_cell(cli.blue_boxes, cli.random_objects);
    let env = race_env::EnvConfig::for_track(track.clone());
    let setup = Setup {
        stem: format!("box_attribution-{}-{}", track.name, cell.replace(' ', "-")),
        window: ((cli.window_s / env.dt_s).round() as usize).max(1),
        track,
        cell,
        blue,
        objects,
    };
    let placements: Vec<u64> = match cli.placement {
        Some(k) => vec![k],
        None => (0..cli.placements).collect(),
    };
    let mut student = student_from(&registry, &spath)?;
    let mut shadow = student_from(&registry, &spath)?;
    let (_, mut teacher) = teacher_model_of(&registry, &spath)?;
    let encoder = byol_encoder::Encoder::load(&student.encoder_path)?;
    let camera = student.student.camera();
    let new_renderer = || {
        Renderer::new(RendererConfig {
            camera,
            ..Default::default()
        })
    };
    let (mut r_clean, mut r_dist) = (new_renderer()?, new_renderer()?);
    println!(
        "{}; {}, placements {placements:?}; window {} steps",
        student.describe(),
        setup.cell,
        setup.window
    );
    std::fs::create_dir_all(&cli.out_dir)?;
    let bar = race_pipeline::cli::progress_bar(placements.len() as u64, "placements");
    let mut outputs = Vec::new();
    for &k in &placements {
        outputs.push(run_placement(
            &cli,
            &setup,
            k,
            &mut student,
            &mut shadow,
            &mut teacher,
            &encoder,
            &mut r_clean,
            &mut r_dist,
        )?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let pooled = pool(
        &outputs
            .iter()
            .map(|o| o.flights.clone())
            .collect::<Vec<_>>(),
    );
    let mut md = format!(
        "# {} on {}, {}: distractors taken out\n\n`{}`\n\nEach row: the placements' episodes flown again with `k` distractors taken out, pooled over placements {placements:?} (and the random draws) [95 % Wilson interval, episodes taken as independent]; per placement in order. Without any distractor: {} of {} episodes.\n\n| taken out | chosen | success | per placement |\n|---|---|---|---|\n",
        spath.display(),
        setup.track.name,
        setup.cell,
        race_pipeline::manifest::command_line(),
        outputs.iter().map(|o| o.clean_successes).sum::<usize>(),
        outputs.len() * cli.episodes,
    );
    for r in &pooled {
        let per: Vec<String> = r.per_placement.iter().map(|p| format!("{p:.1}")).collect();
        md.push_str(&format!(
            "| {} | {} | {}/{} = {:.2} [{:.2}, {:.2}] | {} |\n",
            r.removed,
            if r.removed == 0 {
                "none (whole placement)"
            } else {
                rule_name(r.rule)
            },
            r.successes,
            r.episodes,
            r.success_rate,
            r.ci95_low,
            r.ci95_high,
            per.join(" ")
        ));
    }
    let ag: Vec<&Agreement> = outputs.iter().map(|o| &o.agreement).collect();
    let sum = |f: &dyn Fn(&Agreement) -> usize| ag.iter().map(|a| f(a)).sum::<usize>();
    let per = |f: &dyn Fn(&EmbeddingAttribution) -> String| {
        outputs
            .iter()
            .map(|o| f(&o.embedding))
            .collect::<Vec<_>>()
            .join(" ")
    };
    md.push_str(&format!(
        "\nThe encoder at the start view, per placement: |z − z_clean| {} (the placed view standardised with the clean view's mean and std: {}); detections clean {}, placed {}, placed and so standardised {}.\n",
        per(&|e| format!("{:.3}", e.all)),
        per(&|e| format!("{:.3}", e.all_clean_stats)),
        per(&|e| e.detections_clean.to_string()),
        per(&|e| e.detections_all.to_string()),
        per(&|e| e.detections_all_clean_stats.to_string()),
    ));
    md.push_str(&format!(
        "\nThe encoder at the start view (detections of score ≥ {}): per placement, Spearman of the action's and the embedding's drop over the distractors in view {}; of the action's top 3, {} of {} among the embedding's top 3 and {} adding a detection alone; of all {} in view, {} adding a detection alone.\n",
        cli.min_score,
        ag.iter()
            .map(|a| a.spearman_drops.map_or("–".into(), |r| format!("{r:.2}")))
            .collect::<Vec<_>>()
            .join(" "),
        sum(&|a| a.top3_shared),
        3 * ag.len(),
        sum(&|a| a.top3_adding_detections),
        sum(&|a| a.in_view),
        sum(&|a| a.in_view_adding_detections),
    ));
    print!("{md}");
    // Every distractor in view of every placement: effect against place.
    let effects: Vec<(f32, &DistractorEffect)> = outputs
        .iter()
        .flat_map(|o| {
            o.attribution
                .effects
                .iter()
                .filter(|e| e.image_share > 0.0)
                .map(|e| (o.attribution.all, e))
        })
        .collect();
    let points = |x: &dyn Fn(&DistractorEffect) -> Option<f64>,
                  y: &dyn Fn(f32, &DistractorEffect) -> f64| {
        effects
            .iter()
            .filter_map(|&(all, e)| x(e).map(|v| (v, y(all, e))))
            .collect::<Vec<_>>()
    };
    let drop = |all: f32, e: &DistractorEffect| e.drop_without(all) as f64;
    let alone = |_: f32, e: &DistractorEffect| e.alone as f64;
    let gate_px = |e: &DistractorEffect| e.gate_distance_px.map(f64::from);
    let share = |e: &DistractorEffect| Some(100.0 * e.image_share);
    let panel = |title: String, x_label: &str, series: Vec<Series>| Panel {
        title,
        x_label: x_label.into(),
        y_label: "action deviation".into(),
        series,
    };
    let stem = format!("{}{}", setup.stem, flights_suffix(&cli));
    let png = cli.out_dir.join(format!("{stem}.png"));
    scatter_grid(
        &png,
        &[
            panel(
                format!(
                    "{}, {}: every distractor in view, placements {placements:?}",
                    setup.track.name, setup.cell
                ),
                "distance from gate 0's opening in the start view (px)",
                vec![
                    Series::new("drop when left out", points(&gate_px, &drop)),
                    Series::new("alone", points(&gate_px, &alone)),
                ],
            ),
            panel(
                "the same against its size in the image".into(),
                "share of the start view it changes (%)",
                vec![
                    Series::new("drop when left out", points(&share, &drop)),
                    Series::new("alone", points(&share, &alone)),
                ],
            ),
        ],
        2,
        1100,
        420,
    )?;
    let json = cli.out_dir.join(format!("{stem}.json"));
    let out = CellOutput {
        command: race_pipeline::manifest::command_line(),
        track: setup.track.name.clone(),
        student: spath.display().to_string(),
        cell: setup.cell.clone(),
        window_steps: setup.window,
        placements,
        pooled,
    };
    std::fs::write(&json, serde_json::to_string_pretty(&out)?)?;
    std::fs::write(json.with_extension("md"), md)?;
    println!(
        "wrote {}, {} and .md, and per placement {}-p<K>…",
        json.display(),
        png.display(),
        setup.stem
    );
    Ok(())
}
