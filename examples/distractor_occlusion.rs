//! How each distractor placement of the tables covers the next gate, and
//! whether that is what the students' failures follow.
//!
//! `cargo run --release --example distractor_occlusion [-- --track circle] [--blue-boxes 60 | --random-objects 60] [--tables results/tables.json ...]`
//!
//! Flies the teacher (by default the one the shipped student was distilled
//! from: its student follows the same line) through the placements of a
//! Table II distractor cell — placement `k` seeded as `reproduce` seeds it,
//! its episodes from the same env seeds — and reports per placement the
//! share of control steps in which the distractors hide the next gate, the
//! longest such stretch, the share with the camera inside a distractor and
//! the closest pass of one (`race_pipeline::occlusion`). With `--tables`,
//! each tables JSON's per-placement success in that cell is joined in.
//! Writes `results/distractor_occlusion-<track>-<cell>.json` and a PNG of
//! success against the hidden share. No rendering: a few seconds.

#[global_allocator]
static GLOBAL: race_pipeline::ExampleAllocator = mimalloc::MiMalloc;

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use gate_render::DistractorConfig;
use race_env::{EvalConfig, Track};
use race_pipeline::models::{load_teacher, shipped_student_path, teacher_model_of};
use race_pipeline::occlusion::{PlacementOcclusion, occlusion_along_flight, spearman};
use race_pipeline::plot::{Panel, Series, scatter_grid};
use race_pipeline::registry::Registry;
use race_pipeline::tables::HELD_OUT_PLACEMENTS;
use serde::Serialize;

/// Measure how the tables' distractor placements hide the next gate.
#[derive(Parser)]
struct Cli {
    /// Track name or TOML file.
    #[arg(long, default_value = "circle")]
    track: String,
    /// Blue boxes per placement (the cell `<N> blue boxes`).
    #[arg(long, default_value_t = 60, conflicts_with = "random_objects")]
    blue_boxes: usize,
    /// Random objects per placement instead of blue boxes (the cell
    /// `<N> random objects`).
    #[arg(long)]
    random_objects: Option<usize>,
    /// Placements (`reproduce --placements`).
    #[arg(long, default_value_t = 8)]
    placements: u64,
    /// Episodes per placement (`reproduce`'s 10).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// First env seed and placement offset (`reproduce --seed`; by default the
    /// selection draw 0, not the held-out tables' draw).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The state-based policy to fly (a registered name or a checkpoint;
    /// default: the teacher of the track's shipped student).
    #[arg(long)]
    teacher: Option<String>,
    /// Tables JSONs (`reproduce` output) whose per-placement success in
    /// this cell is joined in, one column each.
    #[arg(long, num_args = 1..)]
    tables: Vec<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out_dir: PathBuf,
}

#[derive(Serialize)]
struct Row {
    placement: u64,
    #[serde(flatten)]
    occlusion: PlacementOcclusion,
    /// Success rate of each `--tables` student in this placement.
    success: Vec<Option<f64>>,
}

#[derive(Serialize)]
struct Output {
    track: String,
    cell: String,
    teacher: String,
    tables: Vec<PathBuf>,
    rows: Vec<Row>,
    /// Per tables file: Spearman rank correlation of success with the
    /// hidden share over the placements.
    spearman_hidden_success: Vec<Option<f64>>,
}

fn main() -> Result<()> {
    race_pipeline::cli::init_threads();
    let cli = Cli::parse();
    let registry = Registry::shipped()?;
    let track = Track::load(&cli.track)?;
    let (blue, objects) = match cli.random_objects {
        Some(n) => (0, n),
        None => (cli.blue_boxes, 0),
    };
    if blue + objects == 0 {
        bail!("no distractors: give --blue-boxes N or --random-objects N with N > 0");
    }
    let cell = if blue > 0 {
        format!("{blue} blue boxes")
    } else {
        format!("{objects} random objects")
    };
    let (tpath, mut teacher) = match &cli.teacher {
        Some(t) => {
            let p = registry.resolve(t);
            (p.clone(), load_teacher(&p)?)
        }
        None => {
            let s = shipped_student_path(&registry, &track.name).with_context(|| {
                format!("no student shipped for {}: give --teacher", track.name)
            })?;
            teacher_model_of(&registry, &s)?
        }
    };
    // Per tables file, the cell's per-placement success rates.
    let mut runs: Vec<Vec<f64>> = Vec::new();
    for t in &cli.tables {
        let v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(t).with_context(|| format!("reading {}", t.display()))?,
        )
        .with_context(|| format!("parsing {}", t.display()))?;
        let key = format!("table2/{cell}");
        let r = v[&track.name]["cells"][&key]["runs"]
            .as_array()
            .with_context(|| format!("{}: no cell `{key}` for {}", t.display(), track.name))?
            .iter()
            .map(|x| x.as_f64().context("a run's success rate is not a number"))
            .collect::<Result<Vec<f64>>>()?;
        runs.push(r);
    }
    let mut base = EvalConfig::for_track(track.clone());
    base.episodes = cli.episodes;
    let mut rows = Vec::new();
    println!(
        "{}: {cell}, teacher {}, {} placements × {} episodes",
        track.name,
        tpath.display(),
        cli.placements,
        cli.episodes
    );
    for k in 0..cli.placements {
        let mut c = base.clone();
        c.seed = cli.seed + k * cli.episodes as u64;
        c.distractors = DistractorConfig {
            blue_boxes: blue,
            random_objects: objects,
            seed: HELD_OUT_PLACEMENTS + cli.seed + k,
        };
        let occlusion = occlusion_along_flight(&mut teacher, &c)?;
        let success = runs.iter().map(|r| r.get(k as usize).copied()).collect();
        rows.push(Row {
            placement: k,
            occlusion,
            success,
        });
    }
    let hidden: Vec<f64> = rows.iter().map(|r| r.occlusion.hidden).collect();
    let spearman_hidden_success: Vec<Option<f64>> = (0..runs.len())
        .map(|j| {
            let s: Option<Vec<f64>> = rows.iter().map(|r| r.success[j]).collect();
            s.and_then(|s| spearman(&hidden, &s))
        })
        .collect();
    let names: Vec<String> = cli
        .tables
        .iter()
        .map(|p| {
            p.file_stem()
                .map_or("tables".into(), |s| s.to_string_lossy().into_owned())
        })
        .collect();
    println!();
    println!(
        "| placement | seed | next gate hidden | longest hidden (s) | camera inside | closest (m) | within 0.5 m |{}",
        names.iter().map(|n| format!(" {n} |")).collect::<String>()
    );
    println!(
        "|---|---|---|---|---|---|---|{}",
        "---|".repeat(names.len())
    );
    for r in &rows {
        let o = &r.occlusion;
        println!(
            "| {} | {} | {:.1} % | {:.2} | {:.1} % | {:.2} | {} |{}",
            r.placement,
            o.seed,
            100.0 * o.hidden,
            o.longest_hidden_s,
            100.0 * o.camera_inside,
            o.min_clearance_m,
            o.near_line,
            r.success
                .iter()
                .map(|s| s.map_or(" – |".into(), |s| format!(" {s:.1} |")))
                .collect::<String>()
        );
    }
    for (n, rho) in names.iter().zip(&spearman_hidden_success) {
        match rho {
            Some(r) => println!("{n}: Spearman ρ(hidden share, success) = {r:.2}"),
            None => println!("{n}: success constant over the placements, no correlation"),
        }
    }
    std::fs::create_dir_all(&cli.out_dir)?;
    let stem = format!(
        "distractor_occlusion-{}-{}",
        track.name,
        cell.replace(' ', "-")
    );
    let json = cli.out_dir.join(format!("{stem}.json"));
    let png = cli.out_dir.join(format!("{stem}.png"));
    if !runs.is_empty() {
        let series = names
            .iter()
            .enumerate()
            .map(|(j, n)| {
                Series::new(
                    n.clone(),
                    rows.iter()
                        .filter_map(|r| r.success[j].map(|s| (100.0 * r.occlusion.hidden, s)))
                        .collect(),
                )
            })
            .collect();
        scatter_grid(
            &png,
            &[Panel {
                title: format!("{}, {cell}: one dot per placement", track.name),
                x_label: "steps with the next gate hidden (%)".into(),
                y_label: "student success".into(),
                series,
            }],
            1,
            640,
            420,
        )?;
    }
    race_pipeline::manifest::write_json(
        &json,
        &Output {
            track: track.name.clone(),
            cell,
            teacher: tpath.display().to_string(),
            tables: cli.tables.clone(),
            rows,
            spearman_hidden_success,
        },
    )?;
    if runs.is_empty() {
        println!("wrote {}", json.display());
    } else {
        println!("wrote {}, {}", json.display(), png.display());
    }
    Ok(())
}
