//! Fixed-step integrators for `ẋ = f(x)` on the flat state vector.

use serde::{Deserialize, Serialize};

use crate::model::StateVector;

/// A fixed-step ODE integrator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Integrator {
    /// Explicit (forward) Euler: first order, one derivative per step.
    Euler,
    /// Classic fourth-order Runge–Kutta: four derivatives per step (default).
    #[default]
    Rk4,
}

impl Integrator {
    /// One step of size `h` from `x` for the derivative `f`.
    #[inline]
    pub fn step<F: Fn(&StateVector) -> StateVector>(
        &self,
        f: F,
        x: &StateVector,
        h: f64,
    ) -> StateVector {
        self.step_timed(|_, y| f(y), x, h)
    }

    /// One step of size `h` from `x` for a time-dependent derivative
    /// `f(t, x)`, `t` measured from the step's start (RK4 evaluates it at
    /// `0`, `h/2`, `h/2`, `h`; Euler at `0`).
    #[inline]
    pub fn step_timed<F: Fn(f64, &StateVector) -> StateVector>(
        &self,
        f: F,
        x: &StateVector,
        h: f64,
    ) -> StateVector {
        match self {
            Integrator::Euler => x + f(0.0, x) * h,
            Integrator::Rk4 => {
                let k1 = f(0.0, x);
                let k2 = f(0.5 * h, &(x + k1 * (0.5 * h)));
                let k3 = f(0.5 * h, &(x + k2 * (0.5 * h)));
                let k4 = f(h, &(x + k3 * h));
                x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
            }
        }
    }

    /// Order of accuracy (global error ∝ hᵒʳᵈᵉʳ).
    pub fn order(&self) -> u32 {
        match self {
            Integrator::Euler => 1,
            Integrator::Rk4 => 4,
        }
    }
}
