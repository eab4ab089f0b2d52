//! Compares two arms of students (one per DAgger seed) on their tables.
//!
//! `cargo run --release --example compare_students -- --a-name byol --a T1 T2 … --b-name detection-only --b U1 U2 … [--out results/compare]`
//!
//! Each `T` is a tables file `reproduce --student` wrote (one track), or
//! `results/tables.json@<track>`. Per track: each student's mean success
//! over the Tables II and III cells and the cells at the paper's target,
//! each cell per student and pooled over the arm with its 95 % Wilson
//! interval, and an exact permutation test of the students' means; over
//! all tracks the same test stratified by track
//! (`race_pipeline::compare`). Writes `<out>.json`, `<out>.md` and a bar
//! chart per track, `<out>-<track>.png`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use race_pipeline::compare::{cell_label, compare, load};
use race_pipeline::manifest::write_json;
use race_pipeline::plot::bar_groups;

/// Compare two arms of students on their tables files.
#[derive(Parser)]
struct Cli {
    /// Arm A's name.
    #[arg(long, default_value = "A")]
    a_name: String,
    /// Arm A's tables files (`PATH` or `PATH@TRACK`), any tracks.
    #[arg(long, num_args = 1.., required = true)]
    a: Vec<String>,
    /// Arm B's name.
    #[arg(long, default_value = "B")]
    b_name: String,
    /// Arm B's tables files.
    #[arg(long, num_args = 1.., required = true)]
    b: Vec<String>,
    /// Output stem: `<out>.json`, `<out>.md`, `<out>-<track>.png`.
    #[arg(long, default_value = "results/compare")]
    out: PathBuf,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let a = cli.a.iter().map(|s| load(s)).collect::<Result<Vec<_>>>()?;
    let b = cli.b.iter().map(|s| load(s)).collect::<Result<Vec<_>>>()?;
    let c = compare(&cli.a_name, &a, &cli.b_name, &b)?;
    let md = c.markdown();
    print!("{md}");
    let stem = cli.out.display().to_string();
    if let Some(dir) = cli.out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    write_json(format!("{stem}.json"), &c)?;
    std::fs::write(format!("{stem}.md"), &md)?;
    for t in &c.tracks {
        let labels: Vec<String> = t.cells.iter().map(|k| cell_label(k)).collect();
        let pooled = |arm: &race_pipeline::compare::ArmOnTrack| {
            arm.pooled
                .iter()
                .map(|p| p.success_rate)
                .collect::<Vec<_>>()
        };
        bar_groups(
            format!("{stem}-{}.png", t.track),
            &format!(
                "{}: success pooled over {} / {} students",
                t.track,
                t.a.students.len(),
                t.b.students.len()
            ),
            "success rate",
            &labels,
            &[
                (cli.a_name.clone(), pooled(&t.a)),
                (cli.b_name.clone(), pooled(&t.b)),
            ],
            1400,
            420,
        )?;
    }
    println!("wrote {stem}.json, {stem}.md and {stem}-<track>.png");
    Ok(())
}
