//! Two arms of students compared on their tables, seed against seed.
//!
//! An ablation of the vision pipeline (BYOL against detection only, one
//! augmentation against another) trains several students per arm — one per
//! DAgger seed — and tables each with `reproduce --student`. One student
//! per arm says little: on our tracks two students of one recipe that
//! differ only in the seed can meet the paper in 1 and in 10 of the 12
//! cells. This module reads the tables files of both arms and compares
//! them the way the seeds allow:
//!
//! - per student: the mean success over the cells of Tables II and III
//!   and how many of them meet the paper's target;
//! - per arm and cell: the success pooled over the arm's students, with
//!   the 95 % Wilson interval of the pooled episodes (episode noise only:
//!   the spread between seeds is in the per-student values);
//! - an exact permutation test of the arms' per-student means, stratified
//!   by track (students are exchanged between the arms within a track,
//!   never across tracks): the statistic is the sum over tracks of the
//!   difference of the arms' means, and the p-value counts the
//!   exchanges that give a statistic at least as large. With three
//!   students per arm on one track the smallest one-sided p is
//!   1 / 20 = 0.05.
//!
//! A tables file is named `PATH` or `PATH@TRACK`: `reproduce --student`
//! writes files with one track, `results/tables.json` holds all three and
//! needs the `@TRACK`.
//!
//! ```
//! use race_pipeline::compare::permutation_test;
//! // The students' mean success, three DAgger seeds per arm on one track:
//! // every seed of A above every seed of B is 1 of the 20 ways to split six.
//! let t = permutation_test(&[(vec![0.95, 0.94, 0.96], vec![0.91, 0.93, 0.75])])?;
//! assert_eq!(t.permutations, 20);
//! assert!((t.p_a_greater - 0.05).abs() < 1e-12);
//! # anyhow::Ok(())
//! ```

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use race_env::wilson_interval;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// The fields of one tables cell this module reads (`results/tables.json`
/// and `reproduce --student` write more).
#[derive(Clone, Debug, Deserialize)]
pub struct CellView {
    /// Success rate pooled over the cell's runs.
    pub success_rate: f64,
    /// Episodes pooled.
    pub episodes: usize,
    /// Whether the cell meets the paper's target (absent: no target).
    #[serde(default)]
    pub meets_paper: Option<bool>,
}

#[derive(Deserialize)]
struct TrackView {
    #[serde(default)]
    student_path: Option<String>,
    cells: BTreeMap<String, CellView>,
}

/// One student's tables on one track.
#[derive(Clone, Debug)]
pub struct StudentTables {
    /// The tables file (`PATH` or `PATH@TRACK` as given).
    pub source: String,
    /// The track.
    pub track: String,
    /// The student checkpoint the tables name, if they do.
    pub student_path: Option<String>,
    /// Every cell of the file's track, keyed as in the file
    /// (`table2/hue +0.5`, `table3/0.20`, …).
    pub cells: BTreeMap<String, CellView>,
}

/// Splits `PATH@TRACK` into the path and the track (`PATH` alone: no
/// track; an `@` inside a directory name is part of the path).
fn split_spec(spec: &str) -> (&str, Option<&str>) {
    match spec.rsplit_once('@') {
        Some((p, t)) if !t.contains('/') => (p, Some(t)),
        _ => (spec, None),
    }
}

/// Reads one tables file: `PATH` (a file with one track) or `PATH@TRACK`.
pub fn load(spec: &str) -> Result<StudentTables> {
    let (path, track) = split_spec(spec);
    let (path, track) = (PathBuf::from(path), track.map(str::to_string));
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("reading tables file {}", path.display()))?;
    let mut tracks: BTreeMap<String, TrackView> =
        serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not a tables file (`reproduce` writes them: a map from track to its cells)",
                path.display()
            )
        })?;
    let names: Vec<String> = tracks.keys().cloned().collect();
    let track = match track {
        Some(t) => t,
        None if names.len() == 1 => names[0].clone(),
        None => bail!(
            "{} holds the tracks {}: name one as {}@TRACK",
            path.display(),
            names.join(", "),
            path.display()
        ),
    };
    let view = tracks.remove(&track).with_context(|| {
        format!(
            "{} has no track `{track}` (it has {})",
            path.display(),
            names.join(", ")
        )
    })?;
    for (key, cell) in &view.cells {
        if !(0.0..=1.0).contains(&cell.success_rate) || cell.episodes == 0 {
            bail!(
                "{}: cell `{key}` has success rate {} over {} episodes",
                path.display(),
                cell.success_rate,
                cell.episodes
            );
        }
    }
    Ok(StudentTables {
        source: spec.to_string(),
        track,
        student_path: view.student_path,
        cells: view.cells,
    })
}

/// Whether a cell key is one of Tables II and III (the robustness cells).
pub fn is_robustness_cell(key: &str) -> bool {
    key.starts_with("table2/") || key.starts_with("table3/")
}

/// The order of the cells in the paper's tables: Table II's brightness,
/// hue, blue boxes, random objects, then Table III by noise level.
fn table_order(key: &str) -> (u8, usize, String) {
    const TABLE2: [&str; 8] = [
        "brightness 0.5",
        "brightness 0.8",
        "hue -0.5",
        "hue +0.5",
        "10 blue boxes",
        "60 blue boxes",
        "10 random objects",
        "60 random objects",
    ];
    if let Some(k) = key.strip_prefix("table2/") {
        let i = TABLE2.iter().position(|t| *t == k).unwrap_or(TABLE2.len());
        (2, i, k.to_string())
    } else if let Some(k) = key.strip_prefix("table3/") {
        (3, 0, k.to_string())
    } else {
        (9, 0, key.to_string())
    }
}

/// A short label of a cell key: `hue +0.5`, `noise 0.20`, `Table I`.
pub fn cell_label(key: &str) -> String {
    if let Some(k) = key.strip_prefix("table2/") {
        k.to_string()
    } else if let Some(k) = key.strip_prefix("table3/") {
        format!("noise {k}")
    } else if let Some(k) = key.strip_prefix("table1/") {
        format!("Table I {k}")
    } else {
        key.to_string()
    }
}

/// One student's summary over the compared cells.
#[derive(Clone, Debug, Serialize)]
pub struct StudentSummary {
    /// The tables file.
    pub source: String,
    /// The student checkpoint the tables name.
    pub student_path: Option<String>,
    /// Mean success over the compared cells.
    pub mean_success: f64,
    /// Compared cells that meet the paper's target.
    pub cells_met: usize,
    /// Table I student success, if tabled.
    pub table1_success: Option<f64>,
    /// Success per compared cell, in `TrackComparison::cells` order.
    pub success: Vec<f64>,
}

/// One arm's cell, pooled over its students.
#[derive(Clone, Debug, Serialize)]
pub struct PooledCell {
    /// Successes over all the arm's episodes of this cell.
    pub success_rate: f64,
    /// 95 % Wilson interval of the pooled episodes.
    pub ci95_low: f64,
    /// Upper end of the interval.
    pub ci95_high: f64,
    /// Episodes pooled.
    pub episodes: usize,
    /// The lowest success of one student.
    pub worst_student: f64,
}

/// One arm on one track.
#[derive(Clone, Debug, Serialize)]
pub struct ArmOnTrack {
    /// Each student.
    pub students: Vec<StudentSummary>,
    /// Each compared cell pooled over the students, in `cells` order.
    pub pooled: Vec<PooledCell>,
    /// Mean of the students' mean success.
    pub mean_success: f64,
}

/// Both arms on one track.
#[derive(Clone, Debug, Serialize)]
pub struct TrackComparison {
    /// The track.
    pub track: String,
    /// The compared cells: Tables II and III cells every student has.
    pub cells: Vec<String>,
    /// Robustness cells some students have and others do not (left out).
    pub cells_left_out: Vec<String>,
    /// Arm A.
    pub a: ArmOnTrack,
    /// Arm B.
    pub b: ArmOnTrack,
    /// The permutation test of the students' mean success, this track alone.
    pub test: PermutationTest,
    /// The same test on the students' count of cells at the paper's target.
    pub test_cells_met: PermutationTest,
}

/// The result of a permutation test of arm A's per-student means against
/// arm B's.
#[derive(Clone, Debug, Serialize)]
pub struct PermutationTest {
    /// Sum over tracks of (mean of A's students − mean of B's).
    pub statistic: f64,
    /// P(statistic ≥ observed) under exchange: evidence that A > B.
    pub p_a_greater: f64,
    /// P(statistic ≤ observed): evidence that B > A.
    pub p_b_greater: f64,
    /// P(|statistic| ≥ |observed|).
    pub p_two_sided: f64,
    /// Exchanges counted.
    pub permutations: u64,
    /// Whether every exchange was enumerated (else a seeded sample).
    pub exact: bool,
}

/// Both arms on every track, and the test stratified over the tracks.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    /// Arm A's name.
    pub a_name: String,
    /// Arm B's name.
    pub b_name: String,
    /// Per track, in name order.
    pub tracks: Vec<TrackComparison>,
    /// The permutation test of the students' mean success over all
    /// tracks, students exchanged within their track only.
    pub test: PermutationTest,
    /// The same test on the students' count of cells at the paper's target.
    pub test_cells_met: PermutationTest,
}

/// Exchanges enumerated before the test switches to a seeded sample.
pub const MAX_EXACT_PERMUTATIONS: u64 = 2_000_000;
/// Exchanges sampled when there are more than [`MAX_EXACT_PERMUTATIONS`].
pub const SAMPLED_PERMUTATIONS: u64 = 200_000;

/// C(n, k), saturating at `u64::MAX` (then the test samples).
fn binomial(n: usize, k: usize) -> u64 {
    let c = (0..k).try_fold(1u128, |acc, i| {
        acc.checked_mul((n - i) as u128)
            .map(|x| x / (i + 1) as u128)
    });
    c.and_then(|c| u64::try_from(c).ok()).unwrap_or(u64::MAX)
}

/// All subsets of `k` of `0..n`, as index lists.
fn subsets(n: usize, k: usize) -> Vec<Vec<usize>> {
    fn rec(start: usize, n: usize, k: usize, cur: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if cur.len() == k {
            out.push(cur.clone());
            return;
        }
        for i in start..n {
            if n - i < k - cur.len() {
                break;
            }
            cur.push(i);
            rec(i + 1, n, k, cur, out);
            cur.pop();
        }
    }
    let mut out = Vec::new();
    rec(0, n, k, &mut Vec::new(), &mut out);
    out
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// The stratified permutation test: `strata[i] = (a, b)` are the two
/// arms' values on stratum `i` (each arm at least one value). The
/// statistic is Σ_i (mean(a_i) − mean(b_i)); values are exchanged between
/// the arms within each stratum. Exact when the exchanges number at most
/// [`MAX_EXACT_PERMUTATIONS`], else [`SAMPLED_PERMUTATIONS`] seeded draws
/// (the observed split counted once, so p is never 0).
pub fn permutation_test(strata: &[(Vec<f64>, Vec<f64>)]) -> Result<PermutationTest> {
    if strata.is_empty() {
        bail!("a permutation test needs at least one stratum");
    }
    for (i, (a, b)) in strata.iter().enumerate() {
        if a.is_empty() || b.is_empty() {
            bail!(
                "stratum {i} has {} and {} values: each arm needs one",
                a.len(),
                b.len()
            );
        }
        if a.iter().chain(b).any(|v| !v.is_finite()) {
            bail!("stratum {i} has a value that is not finite");
        }
    }
    let observed: f64 = strata.iter().map(|(a, b)| mean(a) - mean(b)).sum();
    // Each stratum's possible differences, one per exchange.
    let pooled: Vec<(Vec<f64>, usize)> = strata
        .iter()
        .map(|(a, b)| (a.iter().chain(b).copied().collect(), a.len()))
        .collect();
    let total = pooled
        .iter()
        .try_fold(1u64, |acc, (v, k)| acc.checked_mul(binomial(v.len(), *k)));
    let eps = 1e-9 * (1.0 + observed.abs());
    let (mut ge, mut le, mut abs_ge, mut n) = (0u64, 0u64, 0u64, 0u64);
    let mut count = |s: f64| {
        n += 1;
        ge += u64::from(s >= observed - eps);
        le += u64::from(s <= observed + eps);
        abs_ge += u64::from(s.abs() >= observed.abs() - eps);
    };
    let diff = |v: &[f64], in_a: &[usize]| {
        let mut a = 0.0;
        let mut mask = vec![false; v.len()];
        for &i in in_a {
            a += v[i];
            mask[i] = true;
        }
        let b: f64 = v
            .iter()
            .zip(&mask)
            .filter(|(_, m)| !**m)
            .map(|(x, _)| x)
            .sum();
        a / in_a.len() as f64 - b / (v.len() - in_a.len()) as f64
    };
    let exact = matches!(total, Some(t) if t <= MAX_EXACT_PERMUTATIONS);
    if exact {
        // Convolve the strata: every combination of one exchange each.
        let mut sums = vec![0.0f64];
        for (v, k) in &pooled {
            let ds: Vec<f64> = subsets(v.len(), *k).iter().map(|s| diff(v, s)).collect();
            sums = sums
                .iter()
                .flat_map(|s| ds.iter().map(move |d| s + d))
                .collect();
        }
        for s in sums {
            count(s);
        }
    } else {
        let mut rng = SmallRng::seed_from_u64(0);
        count(observed);
        for _ in 1..SAMPLED_PERMUTATIONS {
            let mut s = 0.0;
            for (v, k) in &pooled {
                let mut idx: Vec<usize> = (0..v.len()).collect();
                idx.shuffle(&mut rng);
                s += diff(v, &idx[..*k]);
            }
            count(s);
        }
    }
    Ok(PermutationTest {
        statistic: observed,
        p_a_greater: ge as f64 / n as f64,
        p_b_greater: le as f64 / n as f64,
        p_two_sided: abs_ge as f64 / n as f64,
        permutations: n,
        exact,
    })
}

fn summarize(students: &[&StudentTables], cells: &[String]) -> ArmOnTrack {
    let summaries: Vec<StudentSummary> = students
        .iter()
        .map(|s| {
            let success: Vec<f64> = cells.iter().map(|c| s.cells[c].success_rate).collect();
            StudentSummary {
                source: s.source.clone(),
                student_path: s.student_path.clone(),
                mean_success: mean(&success),
                cells_met: cells
                    .iter()
                    .filter(|c| s.cells[*c].meets_paper == Some(true))
                    .count(),
                table1_success: s.cells.get("table1/student").map(|c| c.success_rate),
                success,
            }
        })
        .collect();
    let pooled = cells
        .iter()
        .map(|c| {
            let (mut k, mut n, mut worst) = (0.0f64, 0usize, 1.0f64);
            for s in students {
                let cell = &s.cells[c];
                k += cell.success_rate * cell.episodes as f64;
                n += cell.episodes;
                worst = worst.min(cell.success_rate);
            }
            let k = k.round() as usize;
            let (lo, hi) = wilson_interval(k, n, 1.96);
            PooledCell {
                success_rate: k as f64 / n as f64,
                ci95_low: lo,
                ci95_high: hi,
                episodes: n,
                worst_student: worst,
            }
        })
        .collect();
    let mean_success = mean(&summaries.iter().map(|s| s.mean_success).collect::<Vec<_>>());
    ArmOnTrack {
        students: summaries,
        pooled,
        mean_success,
    }
}

fn means(arm: &ArmOnTrack) -> Vec<f64> {
    arm.students.iter().map(|s| s.mean_success).collect()
}

fn met(arm: &ArmOnTrack) -> Vec<f64> {
    arm.students.iter().map(|s| s.cells_met as f64).collect()
}

/// Compares arm A's students with arm B's, track by track. Every track must
/// have students in both arms.
pub fn compare(
    a_name: &str,
    a: &[StudentTables],
    b_name: &str,
    b: &[StudentTables],
) -> Result<Comparison> {
    let tracks: BTreeSet<&str> = a.iter().chain(b).map(|s| s.track.as_str()).collect();
    if tracks.is_empty() {
        bail!("no tables given");
    }
    let mut out = Vec::new();
    for track in tracks {
        let sa: Vec<&StudentTables> = a.iter().filter(|s| s.track == track).collect();
        let sb: Vec<&StudentTables> = b.iter().filter(|s| s.track == track).collect();
        if sa.is_empty() || sb.is_empty() {
            bail!(
                "track `{track}` has {} student(s) in `{a_name}` and {} in `{b_name}`: both arms need one",
                sa.len(),
                sb.len()
            );
        }
        let all: Vec<&StudentTables> = sa.iter().chain(&sb).copied().collect();
        let every: BTreeSet<String> = all
            .iter()
            .flat_map(|s| s.cells.keys().filter(|k| is_robustness_cell(k)).cloned())
            .collect();
        let (mut cells, left): (Vec<String>, Vec<String>) = every
            .into_iter()
            .partition(|k| all.iter().all(|s| s.cells.contains_key(k)));
        cells.sort_by_key(|k| table_order(k));
        if cells.is_empty() {
            bail!("track `{track}`: no Table II or III cell is in every tables file");
        }
        let arm_a = summarize(&sa, &cells);
        let arm_b = summarize(&sb, &cells);
        let test = permutation_test(&[(means(&arm_a), means(&arm_b))])?;
        let test_cells_met = permutation_test(&[(met(&arm_a), met(&arm_b))])?;
        out.push(TrackComparison {
            track: track.to_string(),
            cells,
            cells_left_out: left,
            a: arm_a,
            b: arm_b,
            test,
            test_cells_met,
        });
    }
    let strata = |f: fn(&ArmOnTrack) -> Vec<f64>| -> Vec<(Vec<f64>, Vec<f64>)> {
        out.iter().map(|t| (f(&t.a), f(&t.b))).collect()
    };
    let test = permutation_test(&strata(means))?;
    let test_cells_met = permutation_test(&strata(met))?;
    Ok(Comparison {
        a_name: a_name.to_string(),
        b_name: b_name.to_string(),
        tracks: out,
        test,
        test_cells_met,
    })
}

fn file_name(source: &str) -> String {
    let (path, track) = split_spec(source);
    let name = Path::new(path)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.to_string());
    match track {
        Some(t) => format!("{name}@{t}"),
        None => name,
    }
}

impl Comparison {
    /// The comparison as Markdown: per track, each student's mean and
    /// cells met, each cell per student and pooled, the tests.
    pub fn markdown(&self) -> String {
        use std::fmt::Write as _;
        let mut md = String::new();
        let (an, bn) = (&self.a_name, &self.b_name);
        let _ = writeln!(md, "# `{an}` against `{bn}`\n");
        let p = |t: &PermutationTest| {
            format!(
                "p({an} > {bn}) = {:.3}, p({bn} > {an}) = {:.3}, two-sided {:.3} ({} {} exchanges)",
                t.p_a_greater,
                t.p_b_greater,
                t.p_two_sided,
                if t.exact { "all" } else { "sampled" },
                t.permutations
            )
        };
        let _ = writeln!(
            md,
            "Mean success over the Tables II and III cells, per student; the test \
             exchanges students between the arms within each track.\n\n\
             All tracks: mean success, statistic (Σ over tracks of the difference of \
             the arms' means) {:+.3}, {}; cells at the paper's target, statistic {:+.2}, {}.\n",
            self.test.statistic,
            p(&self.test),
            self.test_cells_met.statistic,
            p(&self.test_cells_met)
        );
        for t in &self.tracks {
            let _ = writeln!(md, "## {}\n", t.track);
            let list = |arm: &ArmOnTrack| {
                arm.students
                    .iter()
                    .map(|s| format!("{:.3} ({})", s.mean_success, s.cells_met))
                    .collect::<Vec<_>>()
                    .join(" / ")
            };
            let _ = writeln!(
                md,
                "Per student, mean of the {} cells (cells at the paper's target): \
                 `{an}` {} — mean {:.3}; `{bn}` {} — mean {:.3}. Mean success: {}. \
                 Cells at the target: {}.\n",
                t.cells.len(),
                list(&t.a),
                t.a.mean_success,
                list(&t.b),
                t.b.mean_success,
                p(&t.test),
                p(&t.test_cells_met)
            );
            let _ = writeln!(
                md,
                "| cell | `{an}` per student | `{an}` pooled [95 %] | `{bn}` per student | `{bn}` pooled [95 %] |"
            );
            let _ = writeln!(md, "|---|---|---|---|---|");
            for (i, c) in t.cells.iter().enumerate() {
                let per = |arm: &ArmOnTrack| {
                    arm.students
                        .iter()
                        .map(|s| format!("{:.2}", s.success[i]))
                        .collect::<Vec<_>>()
                        .join(" / ")
                };
                let pooled = |arm: &ArmOnTrack| {
                    let q = &arm.pooled[i];
                    format!(
                        "{:.2} [{:.2}, {:.2}]",
                        q.success_rate, q.ci95_low, q.ci95_high
                    )
                };
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} |",
                    cell_label(c),
                    per(&t.a),
                    pooled(&t.a),
                    per(&t.b),
                    pooled(&t.b)
                );
            }
            let _ = writeln!(md);
            let files = |arm: &ArmOnTrack| {
                arm.students
                    .iter()
                    .map(|s| format!("`{}`", file_name(&s.source)))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let _ = writeln!(md, "`{an}`: {}. `{bn}`: {}.", files(&t.a), files(&t.b));
            if !t.cells_left_out.is_empty() {
                let _ = writeln!(
                    md,
                    "Left out (not in every file): {}.",
                    t.cells_left_out.join(", ")
                );
            }
            let _ = writeln!(md);
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tables(track: &str, rates: &[(&str, f64, bool)]) -> StudentTables {
        StudentTables {
            source: format!("{track}.json"),
            track: track.to_string(),
            student_path: None,
            cells: rates
                .iter()
                .map(|&(k, r, m)| {
                    (
                        k.to_string(),
                        CellView {
                            success_rate: r,
                            episodes: 80,
                            meets_paper: Some(m),
                        },
                    )
                })
                .collect(),
        }
    }

    #[test]
    fn three_against_three_has_twenty_exchanges() {
        // Arm A above arm B in every seed: the one split of 20 that is as
        // extreme, p = 1/20 one-sided, 2/20 two-sided.
        let t = permutation_test(&[(vec![0.9, 0.95, 0.92], vec![0.7, 0.8, 0.75])]).unwrap();
        assert!(t.exact);
        assert_eq!(t.permutations, 20);
        assert!((t.p_a_greater - 0.05).abs() < 1e-12);
        assert!((t.p_b_greater - 1.0).abs() < 1e-12);
        assert!((t.p_two_sided - 0.10).abs() < 1e-12);
        // Interleaved arms: no evidence either way.
        let t = permutation_test(&[(vec![0.9, 0.7, 0.8], vec![0.85, 0.75, 0.8])]).unwrap();
        assert!(t.p_a_greater > 0.3 && t.p_b_greater > 0.3);
    }

    #[test]
    fn strata_multiply_and_sampling_agrees_with_enumeration() {
        let strata = vec![
            (vec![0.9, 0.95, 0.92], vec![0.7, 0.8, 0.75]),
            (vec![0.9, 0.95, 0.92], vec![0.7, 0.8, 0.75]),
        ];
        let t = permutation_test(&strata).unwrap();
        assert_eq!(t.permutations, 400);
        // Only the observed split of both strata is as large.
        assert!((t.p_a_greater - 1.0 / 400.0).abs() < 1e-12);
        // Eight values per arm on three strata: 12870³ exchanges, sampled.
        let a: Vec<f64> = (0..8).map(|i| 0.5 + 0.01 * i as f64).collect();
        let b: Vec<f64> = (0..8).map(|i| 0.505 + 0.01 * i as f64).collect();
        let big = vec![(a.clone(), b.clone()); 3];
        let t = permutation_test(&big).unwrap();
        assert!(!t.exact);
        assert_eq!(t.permutations, SAMPLED_PERMUTATIONS);
        assert!(
            t.p_a_greater > 0.5 && t.p_a_greater < 0.9,
            "{}",
            t.p_a_greater
        );
        assert!(permutation_test(&[(vec![], vec![1.0])]).is_err());
        assert!(permutation_test(&[(vec![f64::NAN], vec![1.0])]).is_err());
    }

    #[test]
    fn compare_pools_cells_and_counts_targets() {
        let a = vec![
            tables(
                "circle",
                &[("table2/hue +0.5", 1.0, true), ("table3/0.20", 0.9, true)],
            ),
            tables(
                "circle",
                &[("table2/hue +0.5", 0.5, false), ("table3/0.20", 0.7, false)],
            ),
        ];
        let b = vec![tables(
            "circle",
            &[
                ("table2/hue +0.5", 0.25, false),
                ("table3/0.20", 0.5, false),
                ("table2/60 blue boxes", 0.1, false),
            ],
        )];
        let c = compare("byol", &a, "det", &b).unwrap();
        let t = &c.tracks[0];
        assert_eq!(t.cells, vec!["table2/hue +0.5", "table3/0.20"]);
        assert!((t.test_cells_met.statistic - 1.0).abs() < 1e-12);
        assert_eq!(t.cells_left_out, vec!["table2/60 blue boxes"]);
        assert_eq!(t.a.students[0].cells_met, 2);
        assert!((t.a.students[1].mean_success - 0.6).abs() < 1e-12);
        let hue = &t.a.pooled[0];
        assert_eq!(hue.episodes, 160);
        assert!((hue.success_rate - 0.75).abs() < 1e-12);
        assert!((hue.worst_student - 0.5).abs() < 1e-12);
        assert!(hue.ci95_low < 0.75 && hue.ci95_high > 0.75);
        assert!(c.markdown().contains("| hue +0.5 | 1.00 / 0.50 | 0.75"));
        // A track in one arm only is an error that names it.
        let mut other = a.clone();
        other.push(tables("splits", &[("table3/0.20", 0.9, true)]));
        let err = compare("byol", &other, "det", &b).unwrap_err().to_string();
        assert!(err.contains("splits"), "{err}");
    }

    #[test]
    fn load_names_what_is_wrong() {
        let dir = std::env::temp_dir().join(format!("compare-load-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let two = dir.join("two.json");
        let cell = r#"{"success_rate": 0.5, "episodes": 80, "meets_paper": false}"#;
        std::fs::write(
            &two,
            format!(r#"{{"circle": {{"cells": {{"table3/0.20": {cell}}}}}, "splits": {{"cells": {{}}}}}}"#),
        )
        .unwrap();
        let spec = two.display().to_string();
        let err = load(&spec).unwrap_err().to_string();
        assert!(
            err.contains("circle, splits") && err.contains("@TRACK"),
            "{err}"
        );
        let t = load(&format!("{spec}@circle")).unwrap();
        assert_eq!(t.track, "circle");
        assert!((t.cells["table3/0.20"].success_rate - 0.5).abs() < 1e-12);
        let err = load(&format!("{spec}@figure8")).unwrap_err().to_string();
        assert!(err.contains("no track `figure8`"), "{err}");
        let bad = dir.join("bad.json");
        std::fs::write(&bad, "[1, 2]").unwrap();
        let err = format!("{:#}", load(&bad.display().to_string()).unwrap_err());
        assert!(err.contains("not a tables file"), "{err}");
        let nan = dir.join("rate.json");
        std::fs::write(
            &nan,
            r#"{"circle": {"cells": {"table3/0.20": {"success_rate": 1.5, "episodes": 80}}}}"#,
        )
        .unwrap();
        let err = load(&nan.display().to_string()).unwrap_err().to_string();
        assert!(err.contains("table3/0.20"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
