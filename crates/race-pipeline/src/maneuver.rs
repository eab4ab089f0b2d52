//! Take off, hover, flip, recover: the `quad-dynamics` simulator on its
//! own (the `maneuver` example).
//!
//! A geometric position controller lifts the agile_flight quadrotor from
//! 0.2 m to a 2 m hover, holds it, punches up, commands a full roll flip
//! through the body-rate interface at the airframe's 10 rad/s limit, then
//! hands back to the position controller to recover the hover point.
//!
//!
//! Runs in well under a second. Writes `results/maneuver.csv` (time, phase,
//! position, roll/pitch/yaw, body rates, rotor thrusts) and
//! `results/maneuver.png` (those four groups against time), and prints a
//! summary.

use std::fmt::Write as _;

use crate::plot::{Panel, Series, line_panels};
use anyhow::Result;
use glam::{DVec3, EulerRot};
use quad_dynamics::{Command, PositionController, QuadModel, QuadParams, Reference};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Takeoff,
    Hover,
    Punch,
    Flip,
    Recover,
}

/// Flies the manoeuvre with the airframe preset `airframe`, writes
/// `results/maneuver.csv` and `results/maneuver.png`, and prints a summary.
pub fn run(airframe: &str) -> Result<()> {
    let params = QuadParams::preset(airframe)?;
    let name = params.name.clone();
    let roll_limit = params.body_rate_max_rad_s[0];
    let model = QuadModel::new(params)?;
    let ctrl = PositionController::default();
    let dt = 0.01;
    let hover_point = DVec3::new(0.0, 0.0, 2.0);
    let mut s = model.hover_state(DVec3::new(0.0, 0.0, 0.2), 0.0);
    let mut phase = Phase::Takeoff;
    let mut t = 0.0;
    let mut phase_start = 0.0;
    let mut flip_angle = 0.0;
    let mut min_z_flip = f64::INFINITY;
    let mut flip_time = 0.0;
    let mut csv = String::from(
        "t_s,phase,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,p_rad_s,q_rad_s,r_rad_s,t0_n,t1_n,t2_n,t3_n\n",
    );
    let mut rows: Vec<[f64; 14]> = Vec::new();
    let reference = Reference {
        pos_world: hover_point,
        ..Default::default()
    };
    while t < 9.0 {
        let cmd = match phase {
            Phase::Takeoff | Phase::Hover | Phase::Recover => ctrl.command(&s, &reference),
            Phase::Punch => Command::CollectiveThrustBodyRates {
                thrust_m_s2: 20.0,
                body_rates_rad_s: [0.0; 3],
            },
            Phase::Flip => Command::CollectiveThrustBodyRates {
                thrust_m_s2: 4.0,
                body_rates_rad_s: [roll_limit as f32, 0.0, 0.0],
            },
        };
        let out = model.step(&mut s, &cmd, dt)?;
        t += dt;
        if phase == Phase::Flip {
            flip_angle += s.body_rates_rad_s.x * dt;
            min_z_flip = min_z_flip.min(s.pos_world.z);
        }
        // Phase transitions.
        let next = match phase {
            Phase::Takeoff if t > 2.5 => Some(Phase::Hover),
            Phase::Hover if t - phase_start > 1.5 => Some(Phase::Punch),
            Phase::Punch if t - phase_start > 0.35 => Some(Phase::Flip),
            // Stop commanding the roll a little early: the rate loop's lag
            // carries the last fraction of the turn.
            Phase::Flip if flip_angle > 2.0 * std::f64::consts::PI - 0.35 => Some(Phase::Recover),
            _ => None,
        };
        if let Some(p) = next {
            if phase == Phase::Flip {
                flip_time = t - phase_start;
            }
            phase = p;
            phase_start = t;
        }
        let (yaw, pitch, roll) = s.quat_world_from_body.to_euler(EulerRot::ZYX);
        let p = s.pos_world;
        let w = s.body_rates_rad_s;
        let f = out.rotor_thrust_n;
        writeln!(
            csv,
            "{t:.3},{phase:?},{:.5},{:.5},{:.5},{roll:.5},{pitch:.5},{yaw:.5},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{:.4}",
            p.x, p.y, p.z, w.x, w.y, w.z, f[0], f[1], f[2], f[3]
        )?;
        rows.push([
            t, p.x, p.y, p.z, roll, pitch, yaw, w.x, w.y, w.z, f[0], f[1], f[2], f[3],
        ]);
    }
    std::fs::create_dir_all("results")?;
    std::fs::write("results/maneuver.csv", &csv)?;
    let col = |k: usize| rows.iter().map(|r| (r[0], r[k])).collect::<Vec<_>>();
    let panels = [
        Panel {
            title: format!("{name}: position"),
            x_label: "t [s]".into(),
            y_label: "m".into(),
            series: vec![
                Series::new("x", col(1)),
                Series::new("y", col(2)),
                Series::new("z", col(3)),
            ],
        },
        Panel {
            title: "attitude (ZYX Euler)".into(),
            x_label: "t [s]".into(),
            y_label: "rad".into(),
            series: vec![
                Series::new("roll", col(4)),
                Series::new("pitch", col(5)),
                Series::new("yaw", col(6)),
            ],
        },
        Panel {
            title: "body rates".into(),
            x_label: "t [s]".into(),
            y_label: "rad/s".into(),
            series: vec![
                Series::new("p", col(7)),
                Series::new("q", col(8)),
                Series::new("r", col(9)),
            ],
        },
        Panel {
            title: "rotor thrusts".into(),
            x_label: "t [s]".into(),
            y_label: "N".into(),
            series: (0..4)
                .map(|i| Series::new(format!("T{i}"), col(10 + i)))
                .collect(),
        },
    ];
    line_panels("results/maneuver.png", &panels, 1000, 1200)?;
    let err = (s.pos_world - hover_point).length();
    println!("airframe          {name}");
    println!(
        "flip              {:.0}° of roll in {flip_time:.2} s, lowest point {min_z_flip:.2} m",
        flip_angle.to_degrees()
    );
    println!(
        "final position    {:.3?} m (hover point {hover_point:?}), error {err:.3} m",
        s.pos_world
    );
    println!("final speed       {:.3} m/s", s.vel_world.length());
    println!("wrote             results/maneuver.csv, results/maneuver.png");
    Ok(())
}
