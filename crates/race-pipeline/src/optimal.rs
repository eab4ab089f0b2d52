//! The time-optimal reference: the minimum-time lap of a track
//! (`race_planner`), read from the `time_optimal` example's result file or
//! planned.

use anyhow::Result;
use quad_dynamics::QuadParams;
use race_env::Track;
use race_planner::{PlannerConfig, TimeOptimalPlan};
use serde::Serialize;

/// The time-optimal reference of one track.
#[derive(Clone, Debug, Serialize)]
pub struct TimeOptimalRef {
    /// Minimum lap time (s).
    pub lap_time_s: f64,
    /// The point-mass relaxation's lap (s).
    pub point_mass_bound_s: f64,
    /// The planner's status.
    pub solver_status: String,
    /// Where it came from: the JSON read, or `planned` when computed here.
    pub source: String,
}

/// The minimum-time lap of `track`: read from
/// `results/time-optimal-<track>.json` (written by the `time_optimal`
/// example) when it is there and for the default airframe, else planned
/// now with the default settings and written there.
pub fn time_optimal_of(track: &Track) -> Result<TimeOptimalRef> {
    if let Some(r) = read_time_optimal(track)? {
        return Ok(r);
    }
    let path = result_path(track);
    println!("{}: planning the minimum-time lap (no {path})", track.name);
    let p = race_planner::plan(track, &QuadParams::default(), &PlannerConfig::default())?;
    std::fs::create_dir_all("results")?;
    std::fs::write(&path, serde_json::to_string(&p)?)?;
    Ok(TimeOptimalRef {
        lap_time_s: p.lap_time_s,
        point_mass_bound_s: p.point_mass_bound_s,
        solver_status: p.solver_status,
        source: "planned".into(),
    })
}

/// Where the `time_optimal` example writes the plan of `track`:
/// `results/time-optimal-<track>.json`.
pub fn result_path(track: &Track) -> String {
    format!("results/time-optimal-{}.json", track.name)
}

/// The minimum-time lap of `track` from [`result_path`], `None` when the
/// file is not there; a file that is not a plan of this track for the
/// default airframe is an error naming it.
pub fn read_time_optimal(track: &Track) -> Result<Option<TimeOptimalRef>> {
    let path = result_path(track);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let p: TimeOptimalPlan = serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{path} is not a time-optimal plan: {e}"))?;
    anyhow::ensure!(
        p.track == track.name && p.airframe == QuadParams::default().name,
        "{path} is the plan of `{}` for `{}`, not of `{}` for the default airframe",
        p.track,
        p.airframe,
        track.name
    );
    Ok(Some(TimeOptimalRef {
        lap_time_s: p.lap_time_s,
        point_mass_bound_s: p.point_mass_bound_s,
        solver_status: p.solver_status,
        source: path,
    }))
}
