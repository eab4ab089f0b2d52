//! Collision and gate-crossing geometry (parry3d for sphere–frame tests).

use gate_render::GateSpec;
use glam::Vec3;
use parry3d::math::Pose as PPose;
use parry3d::shape::{Ball, Cuboid};

/// Whether a sphere of radius `radius` at `p` touches any of the gate's four
/// frame boxes (parry3d ball–cuboid intersection).
pub fn touches_frame(gate: &GateSpec, p: Vec3, radius: f32) -> bool {
    // Broad phase: farther than the frame's bounding sphere plus radius.
    let reach =
        Vec3::new(0.5 * gate.depth_m, gate.outer_half_m(), gate.outer_half_m()).length() + radius;
    if p.distance_squared(gate.pose.position) > reach * reach {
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
fn plane_hit(gate: &GateSpec, a: Vec3, b: Vec3) -> Option<(Vec3, bool)> {
    let la = gate.pose.inverse_transform_point(a);
    let lb = gate.pose.inverse_transform_point(b);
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
pub fn pass_clearance_m(gate: &GateSpec, a: Vec3, b: Vec3, radius: f32) -> Option<f32> {
    plane_hit(gate, a, b)
        .map(|(hit, _)| 0.5 * gate.opening_m - hit.y.abs().max(hit.z.abs()) - radius)
}

/// Classifies the segment `a → b` against the gate's plane (`x = 0` in the
/// gate frame). Crossings farther than `miss_margin_m` outside the frame are
/// ignored (`None`), so the gate's plane does not cut the whole room.
pub fn crossing(gate: &GateSpec, a: Vec3, b: Vec3, miss_margin_m: f32) -> Crossing {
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
