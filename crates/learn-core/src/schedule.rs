//! Learning-rate schedules shared by the trainers (PPO, DAgger, BYOL).

use serde::{Deserialize, Serialize};

/// How a learning rate moves from its initial value `lr` to its final value
/// `lr_final` over `total` optimisation steps (or iterations): step `0`
/// uses `lr` and step `total − 1` uses exactly `lr_final`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum LrSchedule {
    /// `lr` throughout (`lr_final` is ignored).
    Constant,
    /// A straight line from `lr` to `lr_final` (default).
    #[default]
    Linear,
    /// Half a cosine from `lr` to `lr_final` (SGDR without restarts).
    Cosine,
}

impl LrSchedule {
    /// The rate at `step` of `total` (steps beyond the end keep `lr_final`;
    /// a run of one step uses `lr`).
    pub fn at(self, lr: f64, lr_final: f64, step: usize, total: usize) -> f64 {
        let f = if total <= 1 {
            0.0
        } else {
            (step as f64 / (total - 1) as f64).min(1.0)
        };
        match self {
            LrSchedule::Constant => lr,
            _ if f >= 1.0 => lr_final,
            LrSchedule::Linear => lr + (lr_final - lr) * f,
            LrSchedule::Cosine => {
                let w = 0.5 * (1.0 + (std::f64::consts::PI * f).cos());
                lr_final + (lr - lr_final) * w
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules_start_at_lr_and_reach_lr_final() {
        for s in [LrSchedule::Linear, LrSchedule::Cosine] {
            assert_eq!(s.at(1e-3, 1e-4, 0, 10), 1e-3);
            assert_eq!(s.at(1e-3, 1e-4, 9, 10), 1e-4, "{s:?}");
            assert_eq!(s.at(1e-3, 1e-4, 50, 10), 1e-4, "{s:?}");
            let mid = s.at(1e-3, 1e-4, 5, 11);
            assert!((mid - 5.5e-4).abs() < 1e-12, "{s:?}: halfway {mid}");
        }
        assert_eq!(LrSchedule::Linear.at(1e-3, 1e-4, 0, 1), 1e-3);
        assert_eq!(LrSchedule::Constant.at(1e-3, 1e-4, 9, 10), 1e-3);
        // Linear is a straight line; cosine is slower at the start.
        let (l, c) = (
            LrSchedule::Linear.at(1.0, 0.0, 1, 11),
            LrSchedule::Cosine.at(1.0, 0.0, 1, 11),
        );
        assert!((l - 0.9).abs() < 1e-12 && c > l, "linear {l}, cosine {c}");
    }
}
