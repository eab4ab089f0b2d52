//! The paper's evaluation grid: Tables I–III and the drift figure.
//!
//! With the shipped weights (each track's registered student, the teacher
//! and encoder its model card names) it runs the evaluation protocol (10
//! episodes, ±0.1 m start jitter) and writes `results/tables.md`,
//! `results/tables.json` and `results/drift.png`:
//!
//! - Table I: teacher and student lap time (mean ± std over the successful
//!   laps) and success rate, and their ratios to the track's minimum-time
//!   lap, with the closest gate pass and the gate-in-view fraction;
//! - Table II: the student under brightness 0.5 and 0.8, hue −0.5 and +0.5,
//!   10 and 60 blue boxes, 10 and 60 random objects;
//! - Table III: the student's success rate with Gaussian noise of std 0.04,
//!   0.12, 0.20 and 0.28 on each component of its state;
//! - the drift figure: teacher and student success rate against position
//!   drift (the student does not observe position; one run per level).
//!
//! Every cell is pooled over several runs of 10 episodes —
//! [`TablesConfig::table1_seeds`] start-jitter seeds for Table I,
//! [`TablesConfig::placements`] runs for each cell of Tables II and III,
//! each with its own start-jitter and noise seeds and, in a distractor cell,
//! its own placement of the distractors — and reported as the pooled
//! success rate with its 95 % Wilson interval and the worst run. No seed is
//! one a training run's round selection used: the runs' env seeds stay
//! below [`SELECTION_SEEDS`], and the distractor placements start at
//! [`HELD_OUT_PLACEMENTS`]. The default draw, [`TABLES_DRAW`], is held out
//! from the choice between students and recipes too: candidates are
//! compared on the [`SELECTION_DRAWS`]. Each cell is marked against the
//! paper's value (its Tables I–III, Flightmare, ten episodes): the target
//! is 0.95 where the paper reports 1.0, the paper's value elsewhere. A
//! track without a shipped student gets "no student" cells; nothing of
//! ours is filled in by hand. The tables' header names each student, its teacher (the one its
//! card names, which Table I and the drift figure fly) and what of the
//! tested disturbances it saw in training. `--quick`: 3 episodes per run,
//! at most 2 runs per cell, one Table I seed, fewer noise and drift levels.
//!
//! `results/tables.json` holds, per track, every cell under `cells`
//! (`table1/teacher`, `table2/60 blue boxes`, `table3/0.20`, …) with
//! `success_rate`, `ci95_low`, `ci95_high`, `placements` (runs), `episodes`,
//! `worst_placement`, each run's rate, the lap time over successful laps,
//! the paper's value and whether the cell meets it.
//!
//! The tables' students are the paper's protocol: they saw none of the
//! tested visual disturbances in training or model selection
//! (`tracks.<t>.student` of the registry). [`TablesConfig::set`] =
//! [`StudentSet::Seen`] (`reproduce --seen`) tables the domain-randomised
//! students instead (`tracks.<t>.student_seen`), into
//! `results/tables-seen.md|json` and `results/drift-seen.png`: the two
//! sets are never mixed in one table.
//!
//! `--student PATH` (with a single `--tracks` entry) evaluates that
//! checkpoint in place of the shipped student and writes
//! `results/tables-<checkpoint name>.md|json` and its drift PNG instead,
//! leaving the shipped tables alone. The embedding-alignment figure comes
//! from `encoder_report`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use gate_render::{DistractorConfig, RenderSettings, Renderer, RendererConfig};
use race_env::{EvalConfig, EvalReport, Policy, Track, evaluate_with_renderer};
use serde::Serialize;

use crate::manifest::{command_line, git_revision, renderer_label, write_json};
use crate::models::{shipped_student_of, shipped_teacher_path, student_from};
use crate::optimal::{TimeOptimalRef, time_optimal_of};
use crate::plot::{Panel, Series, line_panels};
use crate::registry::{Registry, StudentSet};

#[derive(Serialize, Default)]
struct TrackResults {
    /// The rendering device (`race_pipeline::manifest::renderer_label`).
    renderer: String,
    /// The draw flown (`reproduce --seed`): first env seed of every cell and
    /// offset of its placements.
    draw_seed: u64,
    /// Whether that draw is held out or one students were chosen on
    /// ([`draw_label`]).
    draw: String,
    /// The student checkpoint evaluated, if any.
    student_path: Option<String>,
    /// Which students: `unseen` (the paper's protocol, the registry's
    /// default), `seen` (domain-randomised) or `custom` (`--student`).
    student_set: String,
    /// What it saw in training of the tested disturbances
    /// (`race_pipeline::models::training_exposure`).
    student_training: Option<String>,
    /// The teacher checkpoint evaluated (the student's own, from its manifest).
    teacher_path: Option<String>,
    /// Every cell of Tables I–III (`table1/teacher`, `table1/student`,
    /// `table2/<disturbance>`, `table3/<noise std>`): success rate pooled
    /// over its runs with the 95 % Wilson interval.
    cells: BTreeMap<String, Cell>,
    drift_teacher: Vec<(f32, f64)>,
    drift_student: Vec<(f32, f64)>,
    /// The minimum-time lap of the track (`race_planner`), Table I's first row.
    time_optimal: Option<TimeOptimalRef>,
}

/// One table cell pooled over its runs: run `k` flies the protocol's
/// episodes from env seeds `seed + k · episodes` on and, in a distractor
/// cell, places the distractors with seed `HELD_OUT_PLACEMENTS + seed + k`.
#[derive(Serialize)]
struct Cell {
    success_rate: f64,
    ci95_low: f64,
    ci95_high: f64,
    /// Runs pooled (distractor placements, noise or start-jitter seeds).
    placements: usize,
    episodes: usize,
    /// The lowest success rate of one run.
    worst_placement: f64,
    /// Each run's success rate, in run order.
    runs: Vec<f64>,
    /// Over the successful laps of all runs (s).
    lap_time_mean_s: Option<f64>,
    lap_time_std_s: Option<f64>,
    /// The closest gate pass over all runs (m to spare between the drone and
    /// the opening's edge).
    min_gate_clearance_m: Option<f64>,
    /// The episodes' closest passes, averaged over the runs (m).
    mean_min_gate_clearance_m: Option<f64>,
    /// Fraction of steps with the target gate's centre in the image, mean
    /// over the runs.
    gate_in_view_fraction: f64,
    /// The paper's value of this cell (Flightmare, ten episodes), if any.
    paper: Option<f64>,
    /// Whether the cell meets the target against the paper: at least 0.95
    /// where the paper reports 1.0, at least the paper's value elsewhere.
    meets_paper: Option<bool>,
}

/// Mean of `xs` (`None` when empty).
fn mean(xs: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (n, sum) = xs
        .into_iter()
        .fold((0usize, 0.0), |(n, s), x| (n + 1, s + x));
    (n > 0).then(|| sum / n as f64)
}

impl Cell {
    fn pooled(reports: &[EvalReport], paper: Option<f64>) -> Self {
        let episodes: usize = reports.iter().map(|r| r.episodes).sum();
        let successes: usize = reports.iter().map(|r| r.successes).sum();
        let (ci95_low, ci95_high) = race_env::wilson_interval(successes, episodes, 1.96);
        let laps: Vec<f64> = reports
            .iter()
            .flat_map(|r| r.lap_times_s.iter().copied())
            .collect();
        let lap_mean = mean(laps.iter().copied());
        let lap_std = lap_mean.map(|m| {
            (laps.iter().map(|t| (t - m) * (t - m)).sum::<f64>() / laps.len() as f64).sqrt()
        });
        let success_rate = successes as f64 / episodes.max(1) as f64;
        Self {
            success_rate,
            ci95_low,
            ci95_high,
            placements: reports.len(),
            episodes,
            worst_placement: reports
                .iter()
                .map(|r| r.success_rate)
                .fold(f64::INFINITY, f64::min),
            runs: reports.iter().map(|r| r.success_rate).collect(),
            lap_time_mean_s: lap_mean,
            lap_time_std_s: lap_std,
            min_gate_clearance_m: reports
                .iter()
                .filter_map(|r| r.min_gate_clearance_m)
                .reduce(f64::min),
            mean_min_gate_clearance_m: mean(
                reports.iter().filter_map(|r| r.mean_min_gate_clearance_m),
            ),
            gate_in_view_fraction: mean(reports.iter().map(|r| r.gate_in_view_fraction))
                .unwrap_or(0.0),
            paper,
            meets_paper: paper.map(|p| success_rate >= if p >= 1.0 { 0.95 } else { p }),
        }
    }

    /// `12.34 ± 0.05` over the successful laps, `–` without any.
    fn lap(&self) -> String {
        self.lap_time_mean_s.map_or("–".into(), |l| {
            format!("{l:.2} ± {:.2}", self.lap_time_std_s.unwrap_or(0.0))
        })
    }

    /// `0.75 [0.65, 0.83] (0.4)`: pooled rate, Wilson interval, worst run;
    /// `✗` when it misses the paper's target.
    fn markdown(&self) -> String {
        format!(
            "{:.2} [{:.2}, {:.2}] ({:.1}){}",
            self.success_rate,
            self.ci95_low,
            self.ci95_high,
            self.worst_placement,
            if self.meets_paper == Some(false) {
                " ✗"
            } else {
                ""
            }
        )
    }
}

/// The draw the tables fly by default (`reproduce` without `--seed`): env
/// seeds 850–929, placements 10850–10857. Fixed before it was first flown;
/// no choice between students or recipes has looked at it.
pub const TABLES_DRAW: u64 = 850;

/// The draws candidate students and recipes are compared on
/// (`reproduce --seed S`). Defaults before [`TABLES_DRAW`] were chosen on
/// them, the first of them (seed 0) then the tables' own; a choice made
/// on [`TABLES_DRAW`] would make it a selection draw too.
pub const SELECTION_DRAWS: [u64; 4] = [0, 250, 500, 750];

/// What the tables' header says of draw `seed`: held out, a selection
/// draw, or neither.
pub fn draw_label(seed: u64) -> &'static str {
    if seed == TABLES_DRAW {
        "the held-out draw, which no choice of student or recipe has looked at"
    } else if SELECTION_DRAWS.contains(&seed) {
        "a selection draw: students and recipes have been chosen on it"
    } else {
        "a draw that is neither the held-out one nor a selection draw"
    }
}

/// The first distractor placement seed of the tables: held out from model
/// selection, whose probes place their distractors with seeds 7 and
/// 100–199 (`train::student::probe_configs`).
pub const HELD_OUT_PLACEMENTS: u64 = 10_000;

/// The first env seed a training run's per-round evaluation uses (seed
/// `recipe seed + 1000`, env `i` seeded `+ i`); the tables stay below it.
pub const SELECTION_SEEDS: u64 = 1000;

/// `path` relative to the directory holding the registry's `models/` (the
/// repository), so the tables do not name the machine's paths.
fn shown(path: &std::path::Path, registry: &Registry) -> String {
    let base = registry.root().parent().unwrap_or(registry.root());
    path.strip_prefix(base)
        .unwrap_or(path)
        .display()
        .to_string()
}

/// The distractor seed of placement `k` of the tables seeded `seed`
/// (`reproduce --seed`).
pub fn placement_seed(seed: u64, k: u64) -> u64 {
    HELD_OUT_PLACEMENTS + seed + k
}

/// Flies `policy` under `base` `n` times: run `k` with env seeds from
/// `base.seed + k · episodes` (each episode's start jitter and noise its own,
/// no seed shared between runs), `set(config, k)` applied before it.
fn fly(
    policy: &mut dyn Policy,
    base: &EvalConfig,
    mut renderer: Option<&mut Renderer>,
    n: u64,
    set: impl Fn(&mut EvalConfig, u64),
) -> Result<Vec<EvalReport>> {
    (0..n)
        .map(|k| {
            let mut c = base.clone();
            c.seed = base.seed + k * base.episodes as u64;
            set(&mut c, k);
            Ok(evaluate_with_renderer(policy, &c, renderer.as_deref_mut())?)
        })
        .collect()
}

impl TrackResults {
    /// Records the runs of one cell, pooled, with the paper's value.
    fn record(&mut self, key: &str, reports: &[EvalReport], paper: Option<f64>) {
        self.cells.insert(key.into(), Cell::pooled(reports, paper));
    }

    /// The markdown of cell `key` (`no student` when it was not flown).
    fn md(&self, key: &str) -> String {
        self.cells
            .get(key)
            .map_or("no student".into(), Cell::markdown)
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

/// What [`run`] evaluates.
#[derive(Clone, Debug)]
pub struct TablesConfig {
    /// Tracks (built-in names or TOML files).
    pub tracks: Vec<String>,
    /// 3 episodes per run, at most 2 runs per cell and fewer levels.
    pub quick: bool,
    /// First env seed of every cell, and offset of its distractor placements.
    pub seed: u64,
    /// Runs pooled per Table II and III cell (≥ 1; `quick`: at most 2):
    /// distractor placements, noise and start-jitter seeds.
    pub placements: u64,
    /// Start-jitter seeds pooled per Table I cell (≥ 1; `quick`: 1).
    pub table1_seeds: u64,
    /// A student checkpoint to evaluate in place of the shipped one (one track only).
    pub student: Option<PathBuf>,
    /// Which shipped students to table: the paper's protocol (the default,
    /// `results/tables.*`) or the disturbances-seen set
    /// (`results/tables-seen.*`).
    pub set: StudentSet,
}

/// The suffix of the output files: none for the paper-protocol students,
/// `-seen` for the disturbances-seen set, `-<checkpoint stem>` for a custom
/// student (which replaces the shipped set, so a set other than the
/// default is an error).
fn out_suffix(custom: Option<&std::path::Path>, set: StudentSet) -> Result<String> {
    match (custom, set) {
        (Some(p), StudentSet::Unseen) => Ok(format!(
            "-{}",
            p.file_stem().and_then(|s| s.to_str()).unwrap_or("student")
        )),
        (Some(p), set) => anyhow::bail!(
            "a custom student ({}) replaces the shipped set: give it or the `{}` set, not both",
            p.display(),
            set.label()
        ),
        (None, StudentSet::Unseen) => Ok(String::new()),
        (None, set) => Ok(format!("-{}", set.label())),
    }
}

/// Runs the evaluation grid of `cfg` and writes `results/tables.md`,
/// `results/tables.json` and `results/drift.png` (with `student`, the
/// files are named after that checkpoint). Returns the markdown.
pub fn run(cfg: &TablesConfig, registry: &Registry) -> Result<String> {
    let (quick, seed) = (cfg.quick, cfg.seed);
    anyhow::ensure!(cfg.placements >= 1, "placements must be at least 1, got 0");
    anyhow::ensure!(
        cfg.table1_seeds >= 1,
        "table1_seeds must be at least 1, got 0"
    );
    let (episodes, placements, table1_seeds) = if quick {
        (3, cfg.placements.min(2), 1)
    } else {
        (10, cfg.placements, cfg.table1_seeds)
    };
    let last_seed = seed + placements.max(table1_seeds) * episodes as u64;
    anyhow::ensure!(
        last_seed <= SELECTION_SEEDS,
        "seed {seed} with {placements} runs of {episodes} episodes reaches env seed {last_seed}: \
         seeds from {SELECTION_SEEDS} on are the training runs' selection seeds"
    );
    let tracks = &cfg.tracks;
    // Every track loads before any work starts.
    for name in tracks {
        Track::load(name).with_context(|| format!("track `{name}`"))?;
    }
    let custom = cfg.student.clone();
    if custom.is_some() && tracks.len() != 1 {
        anyhow::bail!("a custom student needs exactly one track, got {tracks:?}");
    }
    let suffix = out_suffix(custom.as_deref(), cfg.set)?;
    let (out_base, drift_png) = (
        format!("results/tables{suffix}"),
        format!("results/drift{suffix}.png"),
    );
    let light = |brightness, hue_shift| {
        let render = RenderSettings {
            brightness,
            hue_shift,
        };
        (render, DistractorConfig::default())
    };
    let scene = |blue_boxes, random_objects| {
        let d = DistractorConfig {
            blue_boxes,
            random_objects,
            seed: 0,
        };
        (RenderSettings::default(), d)
    };
    // In the order of the paper's Table II (`paper_table2`).
    let disturbances: Vec<(&str, (RenderSettings, DistractorConfig))> = vec![
        ("brightness 0.5", light(0.5, 0.0)),
        ("brightness 0.8", light(0.8, 0.0)),
        ("hue -0.5", light(1.0, -0.5)),
        ("hue +0.5", light(1.0, 0.5)),
        ("10 blue boxes", scene(10, 0)),
        ("60 blue boxes", scene(60, 0)),
        ("10 random objects", scene(0, 10)),
        ("60 random objects", scene(0, 60)),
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
            draw_seed: seed,
            draw: draw_label(seed).into(),
            time_optimal: Some(time_optimal_of(&track)?),
            student_set: if custom.is_some() {
                "custom".into()
            } else {
                cfg.set.label().into()
            },
            ..Default::default()
        };
        let loaded = match &custom {
            Some(p) => Some(student_from(registry, p)?),
            None => shipped_student_of(registry, &track.name, cfg.set)?,
        };
        let student_path = loaded.as_ref().map(|l| l.path.clone());
        if let Some(l) = &loaded {
            res.student_training = Some(l.exposure());
            res.student_path = Some(shown(&l.path, registry));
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
        res.teacher_path = tpath.map(|p| shown(&p, registry));
        let paper1 = paper_table1(&track.name).map(|_| 1.0);
        if let Some(t) = teacher.as_mut() {
            let reports = fly(t, &base, None, table1_seeds, |_, _| {})?;
            res.record("table1/teacher", &reports, paper1);
            for &d in &drift {
                let mut c = base.clone();
                c.env.disturbances.position_drift_m_s = d;
                let r = evaluate_with_renderer(t, &c, None)?;
                res.drift_teacher.push((d, r.success_rate));
            }
        }
        if let Some(s) = student.as_mut() {
            // The student's camera renders at its encoder's image size.
            let base = {
                let mut c = base.clone();
                c.env.camera = s.camera();
                c
            };
            crate::models::ensure_camera(&mut renderer, &base.env.camera)?;
            let p: &mut dyn Policy = s;
            let r = &mut renderer;
            let reports = fly(p, &base, Some(&mut *r), table1_seeds, |_, _| {})?;
            res.record("table1/student", &reports, paper1);
            let paper2 = paper_table2(&track.name);
            for (i, (label, (render, distractors))) in disturbances.iter().enumerate() {
                let mut c = base.clone();
                c.render = *render;
                let reports = fly(p, &c, Some(&mut *r), placements, |c, k| {
                    if distractors.blue_boxes + distractors.random_objects > 0 {
                        c.distractors = DistractorConfig {
                            seed: placement_seed(seed, k),
                            ..*distractors
                        };
                    }
                })?;
                res.record(&format!("table2/{label}"), &reports, paper2.map(|v| v[i]));
            }
            for &sd in &noise {
                let mut c = base.clone();
                c.env.disturbances.state_noise_std = sd;
                let reports = fly(p, &c, Some(&mut *r), placements, |_, _| {})?;
                res.record(
                    &format!("table3/{sd:.2}"),
                    &reports,
                    paper_table3(&track.name, sd),
                );
            }
            for &d in &drift {
                let mut c = base.clone();
                c.env.disturbances.position_drift_m_s = d;
                let rep = evaluate_with_renderer(p, &c, Some(&mut *r))?;
                res.drift_student.push((d, rep.success_rate));
            }
        }
        println!("{name}: done ({:.0} s)", t0.elapsed().as_secs_f64());
        all.insert(name.clone(), res);
    }

    // Tables.
    let mut md = String::new();
    writeln!(
        md,
        "# Reproduced tables ({episodes} episodes per run; Table I pooled over {table1_seeds} start-jitter seeds, Tables II and III over {placements} runs{})\n",
        if quick { ", --quick" } else { "" }
    )?;
    writeln!(
        md,
        "Students: {}.\n",
        match (&custom, cfg.set) {
            (Some(p), _) => format!("the checkpoint `{}`", p.display()),
            (None, StudentSet::Unseen) =>
                "the paper's protocol, no tested visual disturbance seen in training or model selection (`tracks.<t>.student` of `models/index.toml`; the domain-randomised students are in `tables-seen.md`)".into(),
            (None, StudentSet::Seen) =>
                "domain-randomised, \"disturbances seen\": blue boxes, random objects, brightness and hue changes at other placements and levels than these tables' in training (`tracks.<t>.student_seen` of `models/index.toml`; the paper's protocol is in `tables.md`)".into(),
        }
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
        "Each cell: success rate pooled over its runs [95 % Wilson interval] (worst run); ✗: below the paper's target (0.95 where the paper reports 1.0, the paper's value elsewhere). Run k flies env seeds {seed} + k · {episodes} on; a distractor cell places its distractors with seed {} + k, never a seed a training run's round selection used (its probes: 7 and 100–199; its evaluations: env seeds from {SELECTION_SEEDS}). Draw {seed}: {}.\n",
        placement_seed(seed, 0),
        draw_label(seed)
    )?;
    writeln!(md, "Students and what they saw in training:\n")?;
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
        let t = r.cells.get("table1/teacher");
        let s = r.cells.get("table1/student");
        let ratio = |c: Option<&Cell>| match (c.and_then(|c| c.lap_time_mean_s), &r.time_optimal) {
            (Some(l), Some(o)) => format!("{:.3}", l / o.lap_time_s),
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
            t.map_or("no teacher".into(), Cell::lap),
            t.map_or("–".into(), Cell::markdown),
            s.map_or("no student".into(), Cell::lap),
            s.map_or("–".into(), Cell::markdown),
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
        "\nClean runs of Table I: closest gate pass (m to spare between the 0.15 m drone and the opening's edge; smallest over the episodes / mean of each episode's closest) and the fraction of steps with the next gate in the image:\n"
    )?;
    let pass = |c: Option<&Cell>| match c {
        Some(Cell {
            min_gate_clearance_m: Some(a),
            mean_min_gate_clearance_m: Some(b),
            gate_in_view_fraction: v,
            ..
        }) => format!("{a:.2} / {b:.2}, gate in view {:.0} %", 100.0 * v),
        _ => "–".into(),
    };
    for (name, r) in &all {
        writeln!(
            md,
            "- {name}: teacher {}; student {}",
            pass(r.cells.get("table1/teacher")),
            pass(r.cells.get("table1/student"))
        )?;
    }
    writeln!(
        md,
        "\n## Table II: student success rate under visual disturbances\n"
    )?;
    table_header(&mut md, disturbances.iter().map(|(l, _)| l.to_string()))?;
    for (name, r) in &all {
        write!(md, "| {name} |")?;
        for (l, _) in &disturbances {
            write!(md, " {} |", r.md(&format!("table2/{l}")))?;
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
    writeln!(
        md,
        "\n## Table III: student success rate with state noise (std per component)\n"
    )?;
    table_header(&mut md, noise.iter().map(|sd| format!("{sd:.2}")))?;
    for (name, r) in &all {
        write!(md, "| {name} |")?;
        for sd in &noise {
            write!(md, " {} |", r.md(&format!("table3/{sd:.2}")))?;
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
    let (met, with_paper) = all
        .values()
        .flat_map(|r| r.cells.iter())
        .filter(|(k, _)| !k.starts_with("table1"))
        .filter_map(|(_, c)| c.meets_paper)
        .fold((0, 0), |(m, n), ok| (m + ok as usize, n + 1));
    writeln!(
        md,
        "\nTables II and III: {met} of {with_paper} cells meet the paper's target."
    )?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use race_env::{BaselineConfig, BaselinePolicy};

    fn baseline_runs(n: u64, episodes: usize) -> Vec<EvalReport> {
        let track = Track::load("circle").unwrap();
        let mut base = EvalConfig::for_track(track.clone());
        base.episodes = episodes;
        base.record_trajectories = true;
        let mut policy =
            BaselinePolicy::new(&track, &base.env.airframe, BaselineConfig::default()).unwrap();
        fly(&mut policy, &base, None, n, |_, _| {}).unwrap()
    }

    /// The runs of one cell share no env seed: run 1's first episode is
    /// not run 0's second (as it would be with consecutive base seeds).
    #[test]
    fn the_runs_of_a_cell_fly_distinct_start_states() {
        let runs = baseline_runs(2, 2);
        assert_eq!(runs.len(), 2);
        for r in &runs {
            assert_eq!(r.successes, 2, "{r:?}");
        }
        // Each episode's first recorded position: its jittered start.
        let starts: Vec<[f32; 3]> = runs
            .iter()
            .flat_map(|r| r.trajectories.iter().map(|t| t[0]))
            .collect();
        assert_eq!(starts.len(), 4);
        for i in 0..4 {
            for j in i + 1..4 {
                assert_ne!(starts[i], starts[j], "episodes {i} and {j}");
            }
        }
    }

    /// The held-out draw shares no env seed and no placement with any
    /// selection draw (8 runs of 10 episodes each), stays below the training
    /// runs' selection seeds, and the header names each draw for what it is.
    #[test]
    fn the_held_out_draw_shares_nothing_with_the_selection_draws() {
        let (runs, episodes) = (8, 10);
        let env = |d: u64| d..d + runs * episodes;
        let placements = |d: u64| placement_seed(d, 0)..placement_seed(d, runs);
        assert!(env(TABLES_DRAW).end <= SELECTION_SEEDS);
        for d in SELECTION_DRAWS {
            assert!(d != TABLES_DRAW);
            let (a, b) = (env(TABLES_DRAW), env(d));
            assert!(
                a.end <= b.start || b.end <= a.start,
                "env seeds of draw {d}"
            );
            let (a, b) = (placements(TABLES_DRAW), placements(d));
            assert!(
                a.end <= b.start || b.end <= a.start,
                "placements of draw {d}"
            );
            assert!(draw_label(d).starts_with("a selection draw"));
        }
        assert!(draw_label(TABLES_DRAW).starts_with("the held-out draw"));
        assert!(draw_label(100).starts_with("a draw that is neither"));
    }

    /// The two student sets never write the same files; a custom student
    /// names its own.
    #[test]
    fn each_student_set_writes_its_own_tables() {
        use std::path::Path;
        assert_eq!(out_suffix(None, StudentSet::Unseen).unwrap(), "");
        assert_eq!(out_suffix(None, StudentSet::Seen).unwrap(), "-seen");
        let p = Path::new("runs/student-x.safetensors");
        assert_eq!(
            out_suffix(Some(p), StudentSet::Unseen).unwrap(),
            "-student-x"
        );
        let e = out_suffix(Some(p), StudentSet::Seen)
            .unwrap_err()
            .to_string();
        assert!(e.contains("student-x") && e.contains("`seen`"), "{e}");
    }

    /// A cell pools its runs' episodes, with the Wilson interval of the
    /// pooled count, the worst run, and the paper's target (0.95 for 1.0).
    #[test]
    fn cells_pool_their_runs_and_mark_the_papers_target() {
        let mut runs = baseline_runs(2, 2);
        // Run 1: one of its two episodes failed.
        runs[1].successes = 1;
        runs[1].success_rate = 0.5;
        runs[1].lap_times_s.truncate(1);
        let c = Cell::pooled(&runs, Some(1.0));
        assert_eq!((c.episodes, c.placements), (4, 2));
        assert_eq!(c.success_rate, 0.75);
        assert_eq!(c.worst_placement, 0.5);
        assert_eq!(c.runs, vec![1.0, 0.5]);
        assert_eq!(
            (c.ci95_low, c.ci95_high),
            race_env::wilson_interval(3, 4, 1.96)
        );
        assert_eq!(c.meets_paper, Some(false));
        let laps: Vec<f64> = runs[0]
            .lap_times_s
            .iter()
            .chain(&runs[1].lap_times_s)
            .copied()
            .collect();
        assert_eq!(c.lap_time_mean_s, Some(laps.iter().sum::<f64>() / 3.0));
        assert_eq!(Cell::pooled(&runs, Some(0.7)).meets_paper, Some(true));
        assert_eq!(Cell::pooled(&runs, None).meets_paper, None);
        assert!(c.markdown().starts_with("0.75 [") && c.markdown().ends_with("(0.5) ✗"));
    }
}
