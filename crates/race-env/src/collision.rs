//! Collision and gate-crossing geometry (parry3d for sphere–frame tests).

use gate_render::Gate;
use glam::Vec3;
use parry3d::math::Pose as PPose;
use parry3d::shape::{Ball, Cuboid};

/// Whether a sphere of radius `radius` at `p` touches any of the gate's four
/// frame boxes (parry3d ball–cuboid intersection).
pub fn touches_frame(gate: &Gate, p: Vec3, radius: f32) -> bool {
    // Broad phase: farther than the frame's bounding sphere plus radius.
    let reach =
        Vec3::new(0.5 * gate.depth_m, gate.outer_half_m(), gate.outer_half_m()).length() + radius;
    if p.distance_squared(gate.position()) > reach * reach {
        return false;
    }
    let ball = Ball::new(radius);
    let ball_pose = PPose::from_translation(p);
    gate.frame_boxes().iter().any(|b| {
        let cuboid = Cuboid::new(b.half_extents);
        let pose = PPose::from_parts(b.pose.position, b.pose.rotation);
        parry3d::query::intersection_test(&ball_pose, &ball, &pose, &cuboid)
            .map(|r| r.intersecting)
            .unwrap_or(false)
    })
}

/// How a step's segment relates to a gate's plane.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Crossing {
    /// The segment does not cross the plane near the gate.
    None,
    /// Crossed inside the opening, in the traversal direction.
    Passed,
    /// Crossed inside the opening against the traversal direction.
    Backwards,
    /// Crossed the plane next to the gate, outside its frame.
    Missed,
}

/// Where the segment `a → b` crosses the gate's plane, in the gate frame,
/// and whether it goes forward (along the traversal axis); `None` when it
/// does not cross it.
fn plane_hit(gate: &Gate, a: Vec3, b: Vec3) -> Option<(Vec3, bool)> {
    let pose = gate.pose();
    let la = pose.inverse_transform_point(a);
    let lb = pose.inverse_transform_point(b);
    if (la.x < 0.0) == (lb.x < 0.0) || la.x == lb.x {
        return None;
    }
    let t = la.x / (la.x - lb.x);
    Some((la + (lb - la) * t, lb.x > la.x))
}

/// How much room a sphere of radius `radius` flying `a → b` through the
/// gate's plane leaves to the opening's nearest edge at the crossing point
/// (m; negative: it overlaps the frame there), `None` when the segment does
/// not cross the plane. The closest-pass metric of
/// [`crate::EpisodeStats::min_gate_clearance_m`].
pub fn pass_clearance_m(gate: &Gate, a: Vec3, b: Vec3, radius: f32) -> Option<f32> {
    plane_hit(gate, a, b)
        .map(|(hit, _)| 0.5 * gate.opening_m - hit.y.abs().max(hit.z.abs()) - radius)
}

/// Classifies the segment `a → b` against the gate's plane (`x = 0` in the
/// gate frame). Crossings farther than `miss_margin_m` outside the frame are
/// ignored (`None`), so the gate's plane does not cut the whole room.
pub fn crossing(gate: &Gate, a: Vec3, b: Vec3, miss_margin_m: f32) -> Crossing {
    let Some((hit, forward)) = plane_hit(gate, a, b) else {
        return Crossing::None;
    };
    let half = 0.5 * gate.opening_m;
    if hit.y.abs() <= half && hit.z.abs() <= half {
        if forward {
            Crossing::Passed
        } else {
            Crossing::Backwards
        }
    } else if hit.y.abs() <= gate.outer_half_m() + miss_margin_m
        && hit.z.abs() <= gate.outer_half_m() + miss_margin_m
    {
        Crossing::Missed
    } else {
        Crossing::None
    }
}

/// Signed distance (m) from `p` to the nearest of the gate's four frame
/// boxes (negative inside one) and the nearest point on that box's surface
/// (parry3d point projection). The planner's keep-out constraints come from
/// it.
pub fn frame_distance_m(gate: &Gate, p: Vec3) -> (f32, Vec3) {
    use parry3d::query::PointQuery;
    let mut best = (f32::INFINITY, p);
    for b in gate.frame_boxes() {
        let cuboid = Cuboid::new(b.half_extents);
        let pose = PPose::from_parts(b.pose.position, b.pose.rotation);
        let proj = cuboid.project_point(&pose, p, false);
        let d = proj.point.distance(p);
        let d = if proj.is_inside { -d } else { d };
        if d < best.0 {
            best = (d, proj.point);
        }
    }
    best
}

/// What one step's segment `p0 → p1` did under the environment's rules: the
/// one definition of gate passing, lap completion and crashes that
/// [`crate::RaceVecEnv`] steps with and that other crates (the time-optimal
/// planner's validation) replay trajectories through.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepJudgement {
    /// The target gate was passed in this step.
    pub passed_gate: bool,
    /// Room left to the opening's edge at the crossing (m), when passed.
    pub clearance_m: Option<f32>,
    /// A lap was completed in this step (the last gate of a lap passed).
    pub lap_completed: bool,
    /// How the episode ends in this step, if it does.
    pub end: Option<crate::EpisodeEnd>,
}

/// Judges the segment `p0 → p1` of a drone that has passed `passed` gates
/// so far: gate crossing (the target is `passed % n`), then collisions
/// with the floor, the walls and ceiling and every gate frame (a sphere of
/// [`crate::DRONE_RADIUS_M`] plus `collision_margin_m`). A crash in the
/// step that finishes the last lap overrides the finish.
pub fn judge_segment(
    track: &crate::Track,
    gates: &[Gate],
    passed: usize,
    p0: Vec3,
    p1: Vec3,
    miss_margin_m: f32,
    collision_margin_m: f32,
) -> StepJudgement {
    use crate::{DRONE_RADIUS_M, EpisodeEnd};
    let n = gates.len();
    let mut out = StepJudgement {
        passed_gate: false,
        clearance_m: None,
        lap_completed: false,
        end: None,
    };
    let target = passed % n;
    match crossing(&gates[target], p0, p1, miss_margin_m) {
        Crossing::Passed => {
            out.passed_gate = true;
            out.clearance_m = pass_clearance_m(&gates[target], p0, p1, DRONE_RADIUS_M);
            out.lap_completed = (passed + 1).is_multiple_of(n);
            if passed + 1 >= track.gates_to_pass() {
                out.end = Some(EpisodeEnd::Finished);
            }
        }
        Crossing::Backwards => out.end = Some(EpisodeEnd::WrongDirection),
        Crossing::Missed => out.end = Some(EpisodeEnd::MissedGate),
        Crossing::None => {}
    }
    if out.end.is_none() || out.end == Some(EpisodeEnd::Finished) {
        let crash = if p1.z - DRONE_RADIUS_M <= track.world_box.min_m[2] {
            Some(EpisodeEnd::Floor)
        } else if !track.world_box.contains(p1, DRONE_RADIUS_M) {
            Some(EpisodeEnd::OutOfBounds)
        } else {
            gates
                .iter()
                .position(|g| touches_frame(g, p1, DRONE_RADIUS_M + collision_margin_m))
                .map(EpisodeEnd::GateCollision)
        };
        if crash.is_some() {
            out.end = crash;
        }
    }
    out
}
