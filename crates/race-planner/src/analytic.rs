//! Closed-form references the planner is checked against.

use quad_dynamics::GRAVITY_M_S2;

/// Minimum time for a point mass with thrust acceleration `‖a‖ ≤ a_max`,
/// gravity and linear drag `−k·v`, to travel `distance_m` horizontally from
/// rest at constant height with a free final velocity: bang-bang, full
/// thrust all the way, its vertical part holding gravity, so the horizontal
/// acceleration is `a_h = √(a_max² − g²)` and
/// `x(t) = a_h/k·t − a_h/k²·(1 − e^{−kt})` (`x = a_h t²/2` without drag).
/// Solved for `x(T) = distance_m` by Newton's method. `None` when the
/// thrust cannot hold gravity.
pub fn straight_line_min_time_s(
    distance_m: f64,
    accel_max_m_s2: f64,
    drag_per_s: f64,
) -> Option<f64> {
    if accel_max_m_s2 <= GRAVITY_M_S2 || distance_m <= 0.0 {
        return None;
    }
    let ah = (accel_max_m_s2 * accel_max_m_s2 - GRAVITY_M_S2 * GRAVITY_M_S2).sqrt();
    let k = drag_per_s;
    if k < 1e-12 {
        return Some((2.0 * distance_m / ah).sqrt());
    }
    // Series for small k·t, where the closed form cancels catastrophically.
    let x = |t: f64| {
        let kt = k * t;
        if kt < 1e-3 {
            ah * t * t * (0.5 - kt / 6.0 + kt * kt / 24.0)
        } else {
            ah / k * t - ah / (k * k) * (1.0 - (-kt).exp())
        }
    };
    let v = |t: f64| ah * t * (-(-k * t).exp_m1() / (k * t));
    let mut t = (2.0 * distance_m / ah).sqrt();
    for _ in 0..100 {
        let step = (x(t) - distance_m) / v(t).max(1e-12);
        t -= step;
        if step.abs() < 1e-14 {
            break;
        }
    }
    Some(t)
}
