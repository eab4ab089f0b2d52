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
    let p = plan_of(track)?;
    Ok(TimeOptimalRef {
        lap_time_s: p.lap_time_s,
        point_mass_bound_s: p.point_mass_bound_s,
        solver_status: p.solver_status,
        source: "planned".into(),
    })
}

/// The minimum-time plan of `track` for the default airframe: the one in
/// [`result_path`] (in the working directory, else in the repository) when
/// it is there and of this track and airframe, else planned now with the
/// default settings and written to the working directory's.
pub fn plan_of(track: &Track) -> Result<TimeOptimalPlan> {
    let path = result_path(track);
    // The working directory's results, then the repository's (committed
    // for the built-in tracks), so a run started elsewhere reads the same
    // reference instead of planning anew.
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(&path);
    for file in [std::path::PathBuf::from(&path), repo] {
        let Ok(text) = std::fs::read_to_string(&file) else {
            continue;
        };
        let p: TimeOptimalPlan = serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{} is not a time-optimal plan: {e}", file.display()))?;
        if p.track == track.name && p.airframe == QuadParams::default().name {
            return Ok(p);
        }
    }
    println!("{}: planning the minimum-time lap (no {path})", track.name);
    let p = race_planner::plan(track, &QuadParams::default(), &PlannerConfig::default())?;
    std::fs::create_dir_all("results")?;
    std::fs::write(&path, serde_json::to_string(&p)?)?;
    Ok(p)
}

/// The positions of a plan's lap, thinned to points at least `spacing_m`
/// apart (the last one kept): a reference path for
/// `race_env::ProgressMode::Reference`.
pub fn reference_path(plan: &TimeOptimalPlan, spacing_m: f64) -> Vec<[f32; 3]> {
    let mut out: Vec<[f64; 3]> = Vec::new();
    for s in &plan.samples {
        let far = out.last().is_none_or(|q| {
            let d: f64 = (0..3).map(|k| (s.pos_m[k] - q[k]).powi(2)).sum();
            d.sqrt() >= spacing_m
        });
        if far {
            out.push(s.pos_m);
        }
    }
    if let (Some(last), Some(s)) = (out.last_mut(), plan.samples.last()) {
        *last = s.pos_m;
    }
    out.into_iter().map(|p| p.map(|v| v as f32)).collect()
}

/// Fraction of a planned lap's time with the next gate's centre in the
/// image of `camera` (the env's, `race_env::EnvConfig::camera`), as the env
/// counts it for a policy: after each step (here: between consecutive
/// samples) gates are judged by the env's rules and the then-next gate is
/// projected from the sampled pose. Compares a policy's gate-in-view
/// fraction with what the minimum-time line itself allows.
pub fn gate_in_view_fraction(
    samples: &[race_planner::Sample],
    track: &Track,
    camera: &gate_render::CameraConfig,
) -> f64 {
    let n = track.gates.len();
    let laps_gates = n * track.laps.max(1) as usize;
    let (mut passed, mut in_view, mut total) = (0usize, 0.0f64, 0.0f64);
    let v3 = |p: [f64; 3]| glam::Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32);
    for w in samples.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let dt = b.t_s - a.t_s;
        if n == 0 || passed >= laps_gates {
            break;
        }
        if dt <= 0.0 {
            // A repeated sample covers no time and crosses nothing.
            continue;
        }
        let jd = race_env::judge_segment(
            track,
            &track.gates,
            passed,
            v3(a.pos_m),
            v3(b.pos_m),
            4.0,
            0.0,
        );
        if jd.passed_gate {
            passed += 1;
        }
        total += dt;
        if passed < laps_gates {
            let [qw, qx, qy, qz] = b.quat_wxyz;
            let rot = glam::Quat::from_xyzw(qx as f32, qy as f32, qz as f32, qw as f32).normalize();
            let pose = gate_render::Pose::new(v3(b.pos_m), rot);
            if camera
                .project(&pose, track.gates[passed % n].position())
                .in_frame
            {
                in_view += dt;
            }
        }
    }
    if total > 0.0 { in_view / total } else { 0.0 }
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

/// Prints the summary of a minimum-time plan of `track` (lap, solver,
/// validation replay) and writes `<out_dir>/time-optimal-<track>.json`, the
/// lap's PNG coloured by speed and the rotor thrusts' and body rates' PNG.
pub fn report(track: &Track, p: &TimeOptimalPlan, out_dir: &std::path::Path) -> Result<()> {
    use crate::plot::{Panel, Series, line_panels, speed_trajectory_png, track_gates};
    use anyhow::Context;
    use race_planner::Sample;
    println!(
        "{}: lap {:.3} s (point-mass bound {:.3} s, ratio {:.3}), max speed {:.1} m/s",
        p.track,
        p.lap_time_s,
        p.point_mass_bound_s,
        p.lap_time_s / p.point_mass_bound_s,
        p.max_speed_m_s
    );
    println!(
        "solver: {} after {} SCP iterations ({} Clarabel iterations), point mass {} after {}; {} keep-out rounds, {} keep-outs; {:.1} s wall",
        p.solver_status,
        p.iterations,
        p.solver_iterations,
        p.point_mass_report.status,
        p.point_mass_report.iterations,
        p.keep_out_rounds,
        p.keep_outs,
        p.wall_time_s
    );
    let v = &p.validation;
    println!(
        "next gate in the image of the env's camera for {:.0} % of the lap",
        100.0
            * gate_in_view_fraction(
                &p.samples,
                track,
                &race_env::EnvConfig::for_track(track.clone()).camera
            )
    );
    println!(
        "replay: {} ({} gates), judged lap {:?} s, max position error {:.4} m, closest frame {:.3} m, min gate clearance {:?}",
        v.end,
        v.gates_passed,
        v.judged_lap_time_s,
        v.max_position_error_m,
        v.closest_frame_m,
        v.min_gate_clearance_m
    );
    std::fs::create_dir_all(out_dir)?;
    let json = out_dir.join(format!("time-optimal-{}.json", track.name));
    std::fs::write(&json, serde_json::to_string(&p)?)
        .with_context(|| format!("writing {}", json.display()))?;
    println!("wrote {}", json.display());
    let png = out_dir.join(format!("time-optimal-{}.png", track.name));
    let points: Vec<[f32; 3]> = p
        .samples
        .iter()
        .map(|s| s.pos_m.map(|v| v as f32))
        .collect();
    let speed: Vec<f32> = p.samples.iter().map(|s| s.speed_m_s as f32).collect();
    speed_trajectory_png(
        &png,
        &format!(
            "{}: minimum-time lap {:.3} s, speed {:.1}–{:.1} m/s (blue → red)",
            track.name,
            p.lap_time_s,
            speed.iter().copied().fold(f32::INFINITY, f32::min),
            p.max_speed_m_s
        ),
        &track_gates(track),
        &points,
        &speed,
        track.world_box.min_m,
        track.world_box.max_m,
    )?;
    let controls = out_dir.join(format!("time-optimal-{}-controls.png", track.name));
    let series = |f: &dyn Fn(&Sample) -> f64, name: &str| {
        Series::new(name, p.samples.iter().map(|s| (s.t_s, f(s))).collect())
    };
    let panels = [
        Panel {
            title: "rotor thrust commands".into(),
            x_label: "t (s)".into(),
            y_label: "N".into(),
            series: (0..4)
                .map(|i| series(&|s| s.rotor_thrust_cmd_n[i], &format!("rotor {i}")))
                .collect(),
        },
        Panel {
            title: "body rates".into(),
            x_label: "t (s)".into(),
            y_label: "rad/s".into(),
            series: ["roll", "pitch", "yaw"]
                .iter()
                .enumerate()
                .map(|(i, n)| series(&|s| s.body_rates_rad_s[i], n))
                .collect(),
        },
    ];
    line_panels(&controls, &panels, 900, 600)?;
    println!("wrote {} and {}", png.display(), controls.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Samples flying from the start towards circle's first gate, with the
    /// drone yawed `yaw_offset` away from the gate.
    fn approach(track: &Track, yaw_offset: f64) -> Vec<race_planner::Sample> {
        let start = track.start.position_m.map(|v| v as f64);
        let gate = track.gates[0].position_m.map(|v| v as f64);
        let d = [gate[0] - start[0], gate[1] - start[1], gate[2] - start[2]];
        let yaw = d[1].atan2(d[0]) + yaw_offset;
        let q = glam::DQuat::from_rotation_z(yaw);
        (0..20)
            .map(|k| {
                let f = 0.8 * k as f64 / 20.0;
                race_planner::Sample {
                    t_s: 0.02 * k as f64,
                    pos_m: [
                        start[0] + f * d[0],
                        start[1] + f * d[1],
                        start[2] + f * d[2],
                    ],
                    vel_m_s: [0.0; 3],
                    speed_m_s: 0.0,
                    quat_wxyz: [q.w, q.x, q.y, q.z],
                    body_rates_rad_s: [0.0; 3],
                    rotor_thrust_cmd_n: [0.0; 4],
                }
            })
            .collect()
    }

    #[test]
    fn gate_in_view_follows_where_the_camera_points() {
        let track = Track::load("circle").expect("built-in track");
        let camera = race_env::EnvConfig::for_track(track.clone()).camera;
        let facing = gate_in_view_fraction(&approach(&track, 0.0), &track, &camera);
        let away = gate_in_view_fraction(&approach(&track, std::f64::consts::PI), &track, &camera);
        assert!(facing > 0.9, "facing the gate: {facing}");
        assert_eq!(away, 0.0, "facing away");
        assert_eq!(gate_in_view_fraction(&[], &track, &camera), 0.0);
    }
}
