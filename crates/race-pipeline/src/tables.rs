//! The paper's evaluation grid: Tables I–III and the drift figure.
//!
//! With the shipped weights (each track's registered student, the teacher
//! and encoder its model card names) it runs the evaluation protocol (10
//! episodes, ±0.1 m start jitter; `--quick`: 3 episodes, fewer levels) and
//! writes `results/tables.md`, `results/tables.json` and
//! `results/drift.png`:
//!
//! - Table I: teacher and student lap time (mean ± std) and success rate;
//! - Table II: the student under brightness 0.5 and 0.8, hue −0.5 and +0.5,
//!   10 and 60 blue boxes, 10 and 60 random objects;
//! - Table III: the student's success rate with Gaussian noise of std 0.04,
//!   0.12, 0.20 and 0.28 on each component of its state;
//! - the drift figure: teacher and student success rate against position
//!   drift (the student does not observe position).
//!
//! Each track's row is followed by the paper's for comparison (its Tables
//! I–III, Flightmare). A track without a shipped student gets "no student"
//! cells; nothing of ours is filled in by hand. The embedding-alignment figure comes from
//! `encoder_report`. The full run renders every step of every episode of
//! the student (about 10 × 20 evaluations per track): 95 s here for the
//! three tracks with the shipped students on the idle machine (245 s with
//! `--placements 8`; 163 s and 210 s with earlier students: how long
//! depends on how long they survive the disturbed episodes); 42–185 s for
//! one track with `--student`. The
//! tables' header names each student, its teacher (the one its manifest
//! names, which Table I and the drift figure fly) and what of the tested
//! disturbances it saw in training, and Table I is followed by the
//! closest gate passes.
//!
//! `--student PATH` (with a single `--tracks` entry) evaluates that
//! checkpoint in place of the shipped student and writes
//! `results/tables-<checkpoint name>.md|json` and its drift PNG instead,
//! leaving the shipped tables alone.
//!
//! Table II places its distractors once (seed `--seed`, 0). With
//! `--placements N` (N > 1) each distractor cell is also flown at the
//! placements `seed..seed + N` and a further table gives the success rate
//! pooled over them, with its 95 % Wilson interval and the worst and best
//! placement: with 60 blue boxes the rate depends strongly on where they
//! land. Each placement costs another four evaluations per track.
//! `results/tables.json` holds, per track, every cell of Tables I–III
//! under `cells` (`table1/teacher`, `table2/60 blue boxes`, `table3/0.20`,
//! …) with `success_rate`, `ci95_low`, `ci95_high`, `placements`,
//! `episodes`, the worst placement and the lap time over successful laps.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use gate_render::{DistractorConfig, RenderSettings, Renderer, RendererConfig};
use race_env::{EvalConfig, EvalReport, Policy, Track, evaluate_with_renderer};
use serde::Serialize;

use crate::manifest::{command_line, git_revision, renderer_label, write_json};
use crate::models::{shipped_student, shipped_teacher_path, student_from};
use crate::optimal::{TimeOptimalRef, time_optimal_of};
use crate::plot::{Panel, Series, line_panels};
use crate::registry::Registry;

#[derive(Serialize, Default)]
struct TrackResults {
    /// The rendering device (`race_pipeline::manifest::renderer_label`).
    renderer: String,
    /// The student checkpoint evaluated, if any.
    student_path: Option<String>,
    /// What it saw in training of the tested disturbances
    /// (`race_pipeline::models::training_exposure`).
    student_training: Option<String>,
    /// The teacher checkpoint evaluated (the student's own, from its manifest).
    teacher_path: Option<String>,
    teacher: Option<EvalReport>,
    student: Option<EvalReport>,
    disturbances: BTreeMap<String, EvalReport>,
    state_noise: BTreeMap<String, EvalReport>,
    drift_teacher: Vec<(f32, f64)>,
    drift_student: Vec<(f32, f64)>,
    /// Per distractor cell, the success rate at each placement
    /// (`--placements`; empty with one).
    placements: BTreeMap<String, Vec<(u64, f64)>>,
    /// Every cell of Tables I–III (`table1/teacher`, `table1/student`,
    /// `table2/<disturbance>`, `table3/<noise std>`): success rate pooled
    /// over its placements with the 95 % Wilson interval.
    cells: BTreeMap<String, Cell>,
    /// The minimum-time lap of the track (`race_planner`), Table I's first row.
    time_optimal: Option<TimeOptimalRef>,
}

/// One table cell pooled over its placements (distractor seeds).
#[derive(Serialize)]
struct Cell {
    success_rate: f64,
    ci95_low: f64,
    ci95_high: f64,
    placements: usize,
    episodes: usize,
    /// The lowest success rate of one placement.
    worst_placement: f64,
    /// Over the successful laps of all placements (s).
    lap_time_mean_s: Option<f64>,
    lap_time_std_s: Option<f64>,
}

impl Cell {
    fn pooled(reports: &[&EvalReport]) -> Self {
        let episodes: usize = reports.iter().map(|r| r.episodes).sum();
        let successes: usize = reports.iter().map(|r| r.successes).sum();
        let (ci95_low, ci95_high) = race_env::wilson_interval(successes, episodes, 1.96);
        let laps: Vec<f64> = reports
            .iter()
            .flat_map(|r| r.lap_times_s.iter().copied())
            .collect();
        let mean = (!laps.is_empty()).then(|| laps.iter().sum::<f64>() / laps.len() as f64);
        let std = mean.map(|m| {
            (laps.iter().map(|t| (t - m) * (t - m)).sum::<f64>() / laps.len() as f64).sqrt()
        });
        Self {
            success_rate: successes as f64 / episodes.max(1) as f64,
            ci95_low,
            ci95_high,
            placements: reports.len(),
            episodes,
            worst_placement: reports
                .iter()
                .map(|r| r.success_rate)
                .fold(f64::INFINITY, f64::min),
            lap_time_mean_s: mean,
            lap_time_std_s: std,
        }
    }

    /// `0.75 [0.65, 0.83]`.
    fn markdown(&self) -> String {
        format!(
            "{:.2} [{:.2}, {:.2}]",
            self.success_rate, self.ci95_low, self.ci95_high
        )
    }
}

/// The paper's Table I ratios of lap time to its time-optimal reference:
/// state-based teacher, vision student.
fn paper_ratios(track: &str) -> Option<(f64, f64)> {
    match track {
        "circle" => Some((1.06, 1.06)),
        "figure8" => Some((1.09, 1.08)),
        "splits" => Some((1.10, 1.08)),
        _ => None,
    }
}

/// The paper's student success rates, Table II, in the order of the
/// disturbances below (brightness 0.5, 0.8, hue −0.5, +0.5, 10/60 blue
/// boxes, 10/60 random objects).
fn paper_table2(track: &str) -> Option<[f64; 8]> {
    match track {
        "circle" => Some([1.0; 8]),
        "figure8" => Some([0.8, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.6]),
        "splits" => Some([1.0, 1.0, 1.0, 1.0, 1.0, 0.9, 1.0, 1.0]),
        _ => None,
    }
}

/// The paper's student success rate with state noise of std `sd`, Table III.
fn paper_table3(track: &str, sd: f32) -> Option<f64> {
    let col = [0.04, 0.12, 0.20, 0.28]
        .iter()
        .position(|v| (v - sd).abs() < 1e-4)?;
    let row = match track {
        "circle" => [1.0, 1.0, 1.0, 0.3],
        "figure8" => [1.0, 1.0, 1.0, 0.5],
        "splits" => [1.0, 0.7, 0.4, 0.0],
        _ => return None,
    };
    Some(row[col])
}

/// The paper's Table I lap times (s): state-based teacher, vision student.
fn paper_table1(track: &str) -> Option<(&'static str, &'static str)> {
    match track {
        "circle" => Some(("4.97 ± 0.01", "4.95 ± 0.01")),
        "figure8" => Some(("6.84 ± 0.05", "6.76 ± 0.01")),
        "splits" => Some(("8.74 ± 0.01", "8.58 ± 0.01")),
        _ => None,
    }
}

fn cell(r: &EvalReport) -> String {
    format!("{:.1}", r.successes as f64 / r.episodes as f64)
}

/// A markdown table's header: a `track` column, then `columns`.
fn table_header(md: &mut String, columns: impl IntoIterator<Item = String>) -> std::fmt::Result {
    write!(md, "| track |")?;
    let mut n = 0;
    for c in columns {
        write!(md, " {c} |")?;
        n += 1;
    }
    writeln!(md, "\n|---|{}", "---|".repeat(n))
}

fn lap(r: &EvalReport) -> String {
    r.lap_time_mean_s.map_or("–".into(), |l| {
        format!("{l:.2} ± {:.2}", r.lap_time_std_s.unwrap_or(0.0))
    })
}

/// What [`run`] evaluates.
#[derive(Clone, Debug)]
pub struct TablesConfig {
    /// Tracks (built-in names or TOML files).
    pub tracks: Vec<String>,
    /// 3 episodes per cell and fewer levels.
    pub quick: bool,
    /// Seed of the start jitter and the first distractor placement.
    pub seed: u64,
    /// Distractor placements per Table II distractor cell (≥ 1).
    pub placements: u64,
    /// A student checkpoint to evaluate in place of the shipped one (one track only).
    pub student: Option<PathBuf>,
}

/// Runs the evaluation grid of `cfg` and writes `results/tables.md`,
/// `results/tables.json` and `results/drift.png` (with `student`, the
/// files are named after that checkpoint). Returns the markdown.
pub fn run(cfg: &TablesConfig, registry: &Registry) -> Result<String> {
    let (quick, seed, placements) = (cfg.quick, cfg.seed, cfg.placements);
    anyhow::ensure!(placements >= 1, "placements must be at least 1, got 0");
    let episodes = if quick { 3 } else { 10 };
    let tracks = &cfg.tracks;
    // Every track loads before any work starts.
    for name in tracks {
        Track::load(name).with_context(|| format!("track `{name}`"))?;
    }
    let custom = cfg.student.clone();
    if custom.is_some() && tracks.len() != 1 {
        anyhow::bail!("a custom student needs exactly one track, got {tracks:?}");
    }
    let stem = custom.as_deref().map(|p| {
        p.file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("student")
            .to_string()
    });
    let suffix = stem.map_or(String::new(), |s| format!("-{s}"));
    let (out_base, drift_png) = (
        format!("results/tables{suffix}"),
        format!("results/drift{suffix}.png"),
    );
    let disturbances: Vec<(&str, RenderSettings, DistractorConfig)> = vec![
        (
            "brightness 0.5",
            RenderSettings {
                brightness: 0.5,
                hue_shift: 0.0,
            },
            DistractorConfig::default(),
        ),
        (
            "brightness 0.8",
            RenderSettings {
                brightness: 0.8,
                hue_shift: 0.0,
            },
            DistractorConfig::default(),
        ),
        (
            "hue -0.5",
            RenderSettings {
                brightness: 1.0,
                hue_shift: -0.5,
            },
            DistractorConfig::default(),
        ),
        (
            "hue +0.5",
            RenderSettings {
                brightness: 1.0,
                hue_shift: 0.5,
            },
            DistractorConfig::default(),
        ),
        (
            "10 blue boxes",
            RenderSettings::default(),
            DistractorConfig {
                blue_boxes: 10,
                random_objects: 0,
                seed,
            },
        ),
        (
            "60 blue boxes",
            RenderSettings::default(),
            DistractorConfig {
                blue_boxes: 60,
                random_objects: 0,
                seed,
            },
        ),
        (
            "10 random objects",
            RenderSettings::default(),
            DistractorConfig {
                blue_boxes: 0,
                random_objects: 10,
                seed,
            },
        ),
        (
            "60 random objects",
            RenderSettings::default(),
            DistractorConfig {
                blue_boxes: 0,
                random_objects: 60,
                seed,
            },
        ),
    ];
    let noise: Vec<f32> = if quick {
        vec![0.04, 0.28]
    } else {
        vec![0.04, 0.12, 0.20, 0.28]
    };
    let drift: Vec<f32> = if quick {
        vec![0.0, 0.2, 0.5]
    } else {
        vec![0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0]
    };
    let mut renderer = Renderer::new(RendererConfig::default())?;
    let mut all: BTreeMap<String, TrackResults> = BTreeMap::new();
    let t0 = std::time::Instant::now();
    for name in tracks {
        let track = Track::load(name)?;
        let base = {
            let mut c = EvalConfig::for_track(track.clone());
            c.episodes = episodes;
            c.seed = seed;
            c
        };
        let mut res = TrackResults {
            renderer: renderer_label(&renderer),
            time_optimal: Some(time_optimal_of(&track)?),
            ..Default::default()
        };
        let loaded = match &custom {
            Some(p) => Some(student_from(registry, p)?),
            None => shipped_student(registry, &track.name)?,
        };
        let student_path = loaded.as_ref().map(|l| l.path.clone());
        if let Some(l) = &loaded {
            res.student_training = Some(l.card.training_exposure());
            res.student_path = Some(l.path.display().to_string());
        }
        let mut student = loaded.map(|l| l.student);
        // Table I compares the student with the teacher it was distilled
        // from, as its manifest names it (which must load); a track without
        // a student flies the track's registered teacher when there is one.
        let (tpath, mut teacher) = match &student_path {
            Some(sp) => {
                let (tpath, t) = crate::models::teacher_model_of(registry, sp)?;
                (Some(tpath), Some(t))
            }
            None => match shipped_teacher_path(registry, &track.name) {
                Some(tp) => {
                    let t = crate::models::load_teacher(&tp)?;
                    (Some(tp), Some(t))
                }
                None => (None, None),
            },
        };
        res.teacher_path = tpath.map(|p| p.display().to_string());
        if let Some(t) = teacher.as_mut() {
            let r = evaluate_with_renderer(t, &base, None)?;
            res.cells
                .insert("table1/teacher".into(), Cell::pooled(&[&r]));
            res.teacher = Some(r);
            for &d in &drift {
                let mut c = base.clone();
                c.env.disturbances.position_drift_m_s = d;
                let r = evaluate_with_renderer(t, &c, None)?;
                res.drift_teacher
                    .push((d, r.successes as f64 / r.episodes as f64));
            }
        }
        if let Some(s) = student.as_mut() {
            let p: &mut dyn Policy = s;
            let r = evaluate_with_renderer(p, &base, Some(&mut renderer))?;
            res.cells
                .insert("table1/student".into(), Cell::pooled(&[&r]));
            res.student = Some(r);
            for (label, render, distractors) in &disturbances {
                let mut c = base.clone();
                c.render = *render;
                c.distractors = *distractors;
                let r = evaluate_with_renderer(p, &c, Some(&mut renderer))?;
                let has_distractors = distractors.blue_boxes + distractors.random_objects > 0;
                let mut more = Vec::new();
                if has_distractors && placements > 1 {
                    let mut rates = vec![(seed, r.success_rate)];
                    for k in seed + 1..seed + placements {
                        c.distractors.seed = k;
                        let rk = evaluate_with_renderer(p, &c, Some(&mut renderer))?;
                        rates.push((k, rk.success_rate));
                        more.push(rk);
                    }
                    res.placements.insert(label.to_string(), rates);
                }
                let all: Vec<&EvalReport> = std::iter::once(&r).chain(more.iter()).collect();
                res.cells
                    .insert(format!("table2/{label}"), Cell::pooled(&all));
                res.disturbances.insert(label.to_string(), r);
            }
            for &sd in &noise {
                let mut c = base.clone();
                c.env.disturbances.state_noise_std = sd;
                let r = evaluate_with_renderer(p, &c, Some(&mut renderer))?;
                res.cells
                    .insert(format!("table3/{sd:.2}"), Cell::pooled(&[&r]));
                res.state_noise.insert(format!("{sd:.2}"), r);
            }
            for &d in &drift {
                let mut c = base.clone();
                c.env.disturbances.position_drift_m_s = d;
                let r = evaluate_with_renderer(p, &c, Some(&mut renderer))?;
                res.drift_student
                    .push((d, r.successes as f64 / r.episodes as f64));
            }
        }
        println!("{name}: done ({:.0} s)", t0.elapsed().as_secs_f64());
        all.insert(name.clone(), res);
    }

    // Tables.
    let mut md = String::new();
    writeln!(
        md,
        "# Reproduced tables ({} episodes per cell{})\n",
        episodes,
        if quick { ", --quick" } else { "" }
    )?;
    writeln!(
        md,
        "Command: `{}` at `{}`, rendered by {}.\n",
        command_line(),
        git_revision(),
        renderer_label(&renderer)
    )?;
    writeln!(
        md,
        "Students (the paper's disturbances are not experienced during training):\n"
    )?;
    for (name, r) in &all {
        if let (Some(p), Some(t)) = (&r.student_path, &r.student_training) {
            let teacher = r.teacher_path.as_deref().unwrap_or("none");
            writeln!(md, "- {name}: `{p}` (teacher `{teacher}`): {t}.")?;
        }
    }
    writeln!(md)?;
    writeln!(
        md,
        "## Table I: lap time (s) and success rate, and the ratio of the lap to the minimum-time lap\n\n| track | teacher lap | teacher success | student lap | student success | teacher / min | student / min |\n|---|---|---|---|---|---|---|"
    )?;
    for (name, r) in &all {
        let t = r.teacher.as_ref();
        let s = r.student.as_ref();
        let ratio =
            |e: Option<&EvalReport>| match (e.and_then(|e| e.lap_time_mean_s), &r.time_optimal) {
                (Some(l), Some(o)) => format!("{:.2}", l / o.lap_time_s),
                _ => "–".into(),
            };
        if let Some(o) = &r.time_optimal {
            writeln!(
                md,
                "| {name} (time-optimal) | {:.2} | – | – | – | 1.00 | 1.00 |",
                o.lap_time_s
            )?;
        }
        writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} | {} |",
            t.map_or("no teacher".into(), lap),
            t.map_or("–".into(), cell),
            s.map_or("no student".into(), lap),
            s.map_or("–".into(), cell),
            ratio(t),
            ratio(s)
        )?;
        if let (Some((t, s)), Some((rt, rs))) = (paper_table1(name), paper_ratios(name)) {
            writeln!(
                md,
                "| {name} (paper) | {t} | 1.0 | {s} | 1.0 | {rt:.2} | {rs:.2} |"
            )?;
        }
    }
    writeln!(
        md,
        "\nMinimum-time laps: `race_planner` (full quadrotor model of the `agile_flight` airframe, motor lag and body-rate limits, frames avoided, the env's lap rule), from `cargo run --release --example time_optimal -- --track <track>`; the point-mass relaxation's lap (a lower bound) beside: {}.",
        all.iter()
            .filter_map(|(n, r)| r.time_optimal.as_ref().map(|o| format!(
                "{n} {:.3} s (bound {:.3} s, {})",
                o.lap_time_s, o.point_mass_bound_s, o.solver_status
            )))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    writeln!(
        md,
        "\nClosest gate pass, clean runs (m to spare between the 0.15 m drone and the opening's edge; smallest over the episodes / mean of each episode's closest):\n"
    )?;
    let pass = |r: Option<&EvalReport>| match r {
        Some(EvalReport {
            min_gate_clearance_m: Some(a),
            mean_min_gate_clearance_m: Some(b),
            ..
        }) => format!("{a:.2} / {b:.2}"),
        _ => "–".into(),
    };
    for (name, r) in &all {
        writeln!(
            md,
            "- {name}: teacher {}, student {}",
            pass(r.teacher.as_ref()),
            pass(r.student.as_ref())
        )?;
    }
    writeln!(
        md,
        "\n## Table II: student success rate under visual disturbances\n"
    )?;
    table_header(&mut md, disturbances.iter().map(|(l, _, _)| l.to_string()))?;
    for (name, r) in &all {
        write!(md, "| {name} |")?;
        for (l, _, _) in &disturbances {
            write!(
                md,
                " {} |",
                r.disturbances.get(*l).map_or("no student".into(), cell)
            )?;
        }
        writeln!(md)?;
        if let Some(p) = paper_table2(name) {
            write!(md, "| {name} (paper) |")?;
            for v in p.iter().take(disturbances.len()) {
                write!(md, " {v:.1} |")?;
            }
            writeln!(md)?;
        }
    }
    if placements > 1 {
        writeln!(
            md,
            "\nTable II's distractor cells over {placements} placements (seeds {seed}–{}): success rate pooled over them [95 % Wilson interval] (worst / best placement)\n",
            seed + placements - 1
        )?;
        let labels: Vec<&str> = disturbances
            .iter()
            .filter(|(_, _, d)| d.blue_boxes + d.random_objects > 0)
            .map(|(l, _, _)| *l)
            .collect();
        table_header(&mut md, labels.iter().map(|l| l.to_string()))?;
        for (name, r) in &all {
            write!(md, "| {name} |")?;
            for l in &labels {
                match (r.placements.get(*l), r.cells.get(&format!("table2/{l}"))) {
                    (Some(v), Some(c)) if !v.is_empty() => {
                        let lo = v.iter().map(|x| x.1).fold(f64::INFINITY, f64::min);
                        let hi = v.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
                        write!(md, " {} ({lo:.1} / {hi:.1}) |", c.markdown())?;
                    }
                    _ => write!(md, " no student |")?,
                }
            }
            writeln!(md)?;
        }
    }
    writeln!(
        md,
        "\n## Table III: student success rate with state noise (std per component)\n"
    )?;
    table_header(&mut md, noise.iter().map(|sd| format!("{sd:.2}")))?;
    for (name, r) in &all {
        write!(md, "| {name} |")?;
        for sd in &noise {
            write!(
                md,
                " {} |",
                r.state_noise
                    .get(&format!("{sd:.2}"))
                    .map_or("no student".into(), cell)
            )?;
        }
        writeln!(md)?;
        write!(md, "| {name} (paper) |")?;
        for &sd in &noise {
            write!(
                md,
                " {} |",
                paper_table3(name, sd).map_or("–".into(), |v| format!("{v:.1}"))
            )?;
        }
        writeln!(md)?;
    }
    writeln!(
        md,
        "\nDrift figure: `{drift_png}`; embedding alignment: `cargo run --release --example encoder_report`."
    )?;
    println!("{md}");
    std::fs::create_dir_all("results")?;
    std::fs::write(format!("{out_base}.md"), &md)?;
    write_json(format!("{out_base}.json"), &all)?;
    let panels: Vec<Panel> = all
        .iter()
        .map(|(name, r)| Panel {
            title: format!("{name}: success rate vs position drift"),
            x_label: "drift (m/s)".into(),
            y_label: "success rate".into(),
            series: vec![
                Series::new(
                    "teacher (state)",
                    r.drift_teacher
                        .iter()
                        .map(|(d, s)| (*d as f64, *s))
                        .collect(),
                ),
                Series::new(
                    "student (vision)",
                    r.drift_student
                        .iter()
                        .map(|(d, s)| (*d as f64, *s))
                        .collect(),
                ),
            ],
        })
        .collect();
    line_panels(&drift_png, &panels, 800, 300 * panels.len().max(1) as u32)?;
    println!(
        "wrote {out_base}.md, {out_base}.json, {drift_png} ({:.0} s)",
        t0.elapsed().as_secs_f64()
    );
    Ok(md)
}
