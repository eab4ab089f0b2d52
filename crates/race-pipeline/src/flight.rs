//! One recorded flight with the camera rendered every step, and its
//! animated GIF (first-person view beside a top view).

use anyhow::{Result, anyhow};
use gate_render::Renderer;
use plotters::prelude::*;
use race_env::{ClosedLoop, EvalConfig, Policy, RaceVecEnv, Track};

/// Frames and positions of one episode.
#[derive(Clone, Debug, Default)]
pub struct Flight {
    /// Camera frames (`side × side × 3` bytes each), one per control step.
    pub frames: Vec<Vec<u8>>,
    /// Image side.
    pub side: usize,
    /// Positions (m), one per control step.
    pub positions: Vec<[f32; 3]>,
    /// How the episode ended.
    pub end: String,
}

/// Flies one episode of `policy` under the protocol `eval` (its env,
/// seed, image disturbances and distractors; one episode whatever
/// `eval.episodes`) from the (jittered) start with the camera rendered
/// every step, up to `max_steps`.
pub fn record_flight(
    policy: &mut dyn Policy,
    eval: &EvalConfig,
    renderer: &mut Renderer,
    max_steps: usize,
) -> Result<Flight> {
    let mut cfg = eval.env.clone();
    cfg.init.along_track_prob = 0.0;
    cfg.init.after_gate_prob = 0.0;
    let mut env = RaceVecEnv::new(cfg.clone(), 1, eval.seed)?;
    renderer.set_scene(&cfg.track.scene().with_distractors(&eval.distractors))?;
    policy.reset(0);
    let mut flight = Flight {
        side: renderer.camera().width as usize,
        ..Default::default()
    };
    // The evaluation's own closed loop, always rendering (the GIF's frames).
    let mut lp = ClosedLoop::new(1);
    for _ in 0..max_steps {
        let position = env.state(0).pos_world.as_vec3().to_array();
        let ended = lp.step(&mut env, policy, Some(renderer), &eval.render, &[false])?;
        flight.frames.push(lp.images().view(0).to_vec());
        flight.positions.push(position);
        if let Some(Some(s)) = ended.into_iter().next() {
            flight.end = s.end.reason();
            break;
        }
    }
    Ok(flight)
}

/// Writes `flight` as an animated GIF: the first-person view (upscaled 4×)
/// beside a top view of the track with the path so far; every `every`-th
/// control step is a frame, played in real time for a `dt_s` control step.
pub fn flight_gif(
    path: &str,
    track: &Track,
    flight: &Flight,
    every: usize,
    dt_s: f64,
) -> Result<()> {
    crate::plot::ensure_font()?;
    let every = every.max(1);
    let scale = 4usize;
    let side = flight.side * scale;
    let delay_ms = ((every as f64 * dt_s * 1000.0) as u32).max(20);
    let root = BitMapBackend::gif(path, (2 * side as u32, side as u32), delay_ms)
        .map_err(|e| anyhow!("{e}"))?
        .into_drawing_area();
    let (lo, hi) = (track.world_box.min_m, track.world_box.max_m);
    let gates = crate::plot::track_gates(track);
    for k in (0..flight.frames.len()).step_by(every) {
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let (left, right) = root.split_horizontally(side as u32);
        let img = &flight.frames[k];
        for y in 0..side {
            for x in 0..side {
                let p = &img[((y / scale) * flight.side + x / scale) * 3..][..3];
                left.draw_pixel((x as i32, y as i32), &RGBColor(p[0], p[1], p[2]))
                    .map_err(|e| anyhow!("{e}"))?;
            }
        }
        let mut chart = ChartBuilder::on(&right)
            .caption(format!("t = {:.2} s", k as f64 * dt_s), ("sans-serif", 14))
            .margin(6)
            .build_cartesian_2d(lo[0] as f64..hi[0] as f64, lo[1] as f64..hi[1] as f64)
            .map_err(|e| anyhow!("{e}"))?;
        for g in &gates {
            let (cx, cy) = (g.center[0] as f64, g.center[1] as f64);
            let (ax, ay) = (g.axis[0] as f64, g.axis[1] as f64);
            let h = g.half_width as f64;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(cx - ay * h, cy + ax * h), (cx + ay * h, cy - ax * h)],
                    RGBColor(20, 40, 200).stroke_width(3),
                )))
                .map_err(|e| anyhow!("{e}"))?;
        }
        chart
            .draw_series(std::iter::once(PathElement::new(
                flight.positions[..=k]
                    .iter()
                    .map(|p| (p[0] as f64, p[1] as f64))
                    .collect::<Vec<_>>(),
                RGBColor(214, 39, 40).stroke_width(2),
            )))
            .map_err(|e| anyhow!("{e}"))?;
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    Ok(())
}
