//! Sequential convex programming for minimum-time multiple shooting.
//!
//! # The problem
//!
//! Nodes `x_0 … x_N` and inputs `u_0 … u_{N−1}`; the intervals are grouped
//! into gate-to-gate segments, segment `j` holding `N_j` intervals of one
//! free duration `Δt_j`:
//!
//! ```text
//! minimise    Σ_j N_j·Δt_j
//! subject to  x_0 = x_start
//!             x_{k+1} = F(x_k, u_k, Δt_{seg(k)})          (dynamics)
//!             u_k ∈ U                                       (box or ball)
//!             p_k inside the world box shrunk by the drone radius
//!             at the last node of segment j: p on gate j's plane, inside its
//!             opening shrunk by the drone radius, n_j·v ≥ v_min
//!             keep-out half-spaces n·p_k ≥ b (frame avoidance)
//!             Δt_min ≤ Δt_j ≤ Δt_max
//! ```
//!
//! # The method
//!
//! Each iteration linearises `F` about the current iterate (forward finite
//! differences, one interval per rayon task), relaxes the linearised
//! dynamics by an ℓ1-penalised slack (so every sub-problem is feasible) and
//! adds a proximal term `ρ/2·‖(z − z̄)/σ‖²` as a soft trust region. The
//! convex sub-problem (a QP, or an SOCP for the ball) is solved by
//! [Clarabel](https://clarabel.org)'s interior-point method. A step is
//! accepted when the exact penalty merit `J = T + w·Σ|defects|` decreases by
//! at least a tenth of what the convex model predicted; `ρ` shrinks after
//! good steps and grows after rejected ones (the SCvx scheme of Mao et al.
//! 2016). It stops when the predicted decrease is below the tolerance and
//! the largest scaled defect is below `defect_tol`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result};
use crate::model::{InputSet, ShootingModel};

/// A gate as a constraint on the last node of its segment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GateConstraint {
    /// Centre of the opening (m).
    pub center_m: [f64; 3],
    /// Traversal direction (unit).
    pub normal: [f64; 3],
    /// In-plane axes of the opening (unit).
    pub axis_y: [f64; 3],
    /// Second in-plane axis (unit).
    pub axis_z: [f64; 3],
    /// Half side of the opening minus the drone radius (m).
    pub half_m: f64,
    /// Smallest speed along the traversal direction at the crossing (m/s).
    pub min_speed_m_s: f64,
}

/// A half-space `normal·p_node ≥ offset_m` on one node's position.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeepOut {
    /// The node.
    pub node: usize,
    /// Unit normal.
    pub normal: [f64; 3],
    /// Offset (m).
    pub offset_m: f64,
}

/// The multiple-shooting problem (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct ShootingProblem {
    /// The fixed first node.
    pub x_start: Vec<f64>,
    /// Intervals of each segment.
    pub segment_intervals: Vec<usize>,
    /// One gate per segment, at its last node.
    pub gates: Vec<GateConstraint>,
    /// Lowest allowed position of every node (m).
    pub pos_lo_m: [f64; 3],
    /// Highest allowed position of every node (m).
    pub pos_hi_m: [f64; 3],
    /// Bounds on each segment's interval duration (s).
    pub dt_bounds_s: (f64, f64),
    /// Frame keep-out half-spaces.
    pub keep_out: Vec<KeepOut>,
}

impl ShootingProblem {
    /// Number of intervals.
    pub fn intervals(&self) -> usize {
        self.segment_intervals.iter().sum()
    }

    /// Segment of each interval.
    pub fn segment_of(&self) -> Vec<usize> {
        self.segment_intervals
            .iter()
            .enumerate()
            .flat_map(|(j, &n)| std::iter::repeat_n(j, n))
            .collect()
    }

    /// Index of the last node of each segment (where its gate is).
    pub fn gate_nodes(&self) -> Vec<usize> {
        self.segment_intervals
            .iter()
            .scan(0, |k, &n| {
                *k += n;
                Some(*k)
            })
            .collect()
    }
}

/// Nodes, inputs and segment durations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// States at the nodes (`N + 1`).
    pub x: Vec<Vec<f64>>,
    /// Inputs of the intervals (`N`).
    pub u: Vec<Vec<f64>>,
    /// Interval duration of each segment (s).
    pub dt_s: Vec<f64>,
}

impl Trajectory {
    /// Total duration `Σ N_j·Δt_j` (s).
    pub fn duration_s(&self, problem: &ShootingProblem) -> f64 {
        problem
            .segment_intervals
            .iter()
            .zip(&self.dt_s)
            .map(|(&n, dt)| n as f64 * dt)
            .sum()
    }
}

/// Settings of the sequential convex programme.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScpSettings {
    /// Iteration limit (default: 300).
    pub max_iterations: usize,
    /// Largest scaled dynamics defect at convergence (default: 1e-5: 10 µm
    /// of position, 1e-3 rad/s of motor speed).
    pub defect_tol: f64,
    /// Predicted merit decrease (s) below which the iterate is stationary
    /// (default: 1e-6).
    pub decrease_tol_s: f64,
    /// Initial ℓ1 penalty on scaled defects (s per unit), raised fourfold
    /// whenever the iterate is stationary with the dynamics violated
    /// (default: 0.5).
    pub defect_weight: f64,
    /// Stationarity window: converged when the lap time changed by less
    /// than `stall_rel_tol` (relative) over this many accepted steps and
    /// the defects are within tolerance (default: 25).
    pub stall_window: usize,
    /// Relative lap-time change of the stationarity window (default: 1e-4).
    pub stall_rel_tol: f64,
    /// Initial proximal weight ρ (default: 1).
    pub rho_init: f64,
    /// Scale σ of the interval durations in the proximal term (s)
    /// (default: 0.01).
    pub dt_scale_s: f64,
}

impl Default for ScpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 1000,
            defect_tol: 1e-5,
            decrease_tol_s: 1e-6,
            defect_weight: 0.5,
            stall_window: 25,
            stall_rel_tol: 1e-4,
            rho_init: 1.0,
            dt_scale_s: 0.01,
        }
    }
}

/// How a solve went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScpReport {
    /// `converged`, or why it stopped.
    pub status: String,
    /// Sequential-convex iterations run.
    pub iterations: usize,
    /// Accepted steps among them.
    pub accepted: usize,
    /// Interior-point iterations of Clarabel, summed.
    pub solver_iterations: u64,
    /// Largest scaled dynamics defect at the end.
    pub max_defect: f64,
    /// Duration of the final trajectory (s).
    pub duration_s: f64,
}

/// Column layout of the decision vector.
struct Layout {
    nx: usize,
    nu: usize,
    n: usize,
    s: usize,
}

impl Layout {
    fn x(&self, k: usize) -> usize {
        k * self.nx
    }
    fn u(&self, k: usize) -> usize {
        (self.n + 1) * self.nx + k * self.nu
    }
    fn dt(&self, j: usize) -> usize {
        (self.n + 1) * self.nx + self.n * self.nu + j
    }
    fn slack(&self, k: usize) -> usize {
        self.dt(self.s) + 2 * k * self.nx
    }
    fn len(&self) -> usize {
        self.slack(self.n)
    }
}

/// Linearisation of one interval: `F̄`, `∂F/∂x` (column-major `nx × nx`),
/// `∂F/∂u`, `∂F/∂Δt`.
struct Lin {
    f: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
}

fn linearise<M: ShootingModel>(
    model: &M,
    x: &[f64],
    u: &[f64],
    dt: f64,
    u_lo: &[f64],
    u_hi: &[f64],
) -> Result<Lin> {
    let (nx, nu) = (model.nx(), model.nu());
    let mut f = vec![0.0; nx];
    model.step(x, u, dt, &mut f)?;
    let mut y = vec![0.0; nx];
    let mut a = vec![0.0; nx * nx];
    let mut xp = x.to_vec();
    for i in 0..nx {
        let h = 1e-6 * x[i].abs().max(1.0) * model.fd_sign_state(i, x[i]);
        xp[i] = x[i] + h;
        model.step(&xp, u, dt, &mut y)?;
        xp[i] = x[i];
        for r in 0..nx {
            a[i * nx + r] = (y[r] - f[r]) / h;
        }
    }
    let mut b = vec![0.0; nx * nu];
    let mut up = u.to_vec();
    for i in 0..nu {
        let mut h = 1e-6 * u[i].abs().max(1.0);
        if u[i] + h > u_hi[i] && u[i] - h >= u_lo[i] {
            h = -h;
        }
        up[i] = u[i] + h;
        model.step(x, &up, dt, &mut y)?;
        up[i] = u[i];
        for r in 0..nx {
            b[i * nx + r] = (y[r] - f[r]) / h;
        }
    }
    let h = 1e-7 * dt.max(1e-3);
    model.step(x, u, dt + h, &mut y)?;
    let c = (0..nx).map(|r| (y[r] - f[r]) / h).collect();
    Ok(Lin { f, a, b, c })
}

/// Scaled defects `|x_{k+1} − F(x_k, u_k, Δt)| / σ` of a trajectory, per
/// interval, and their weighted sum.
fn defects<M: ShootingModel>(
    model: &M,
    problem: &ShootingProblem,
    traj: &Trajectory,
    seg_of: &[usize],
    scale: &[f64],
) -> Result<(f64, f64)> {
    let nx = model.nx();
    let per: Vec<Result<(f64, f64)>> = (0..seg_of.len())
        .into_par_iter()
        .map(|k| {
            let mut f = vec![0.0; nx];
            model.step(&traj.x[k], &traj.u[k], traj.dt_s[seg_of[k]], &mut f)?;
            let mut sum = 0.0;
            let mut max: f64 = 0.0;
            for r in 0..nx {
                let d = (traj.x[k + 1][r] - f[r]).abs() / scale[r];
                sum += d;
                max = max.max(d);
            }
            Ok((sum, max))
        })
        .collect();
    let _ = problem;
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    for p in per {
        let (s, m) = p?;
        sum += s;
        max = max.max(m);
    }
    Ok((sum, max))
}

/// Sparse triplets with row counting.
#[derive(Default)]
struct Rows {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl Rows {
    fn row(&mut self, entries: &[(usize, f64)], b: f64) {
        let r = self.b.len();
        for &(j, v) in entries {
            if v != 0.0 {
                self.i.push(r);
                self.j.push(j);
                self.v.push(v);
            }
        }
        self.b.push(b);
    }
}

/// Solves the problem from `init` (which must satisfy the gate, box and
/// input constraints only approximately: the first sub-problem projects
/// onto them).
pub fn solve<M: ShootingModel>(
    model: &M,
    problem: &ShootingProblem,
    init: &Trajectory,
    settings: &ScpSettings,
) -> Result<(Trajectory, ScpReport)> {
    let (nx, nu) = (model.nx(), model.nu());
    let n = problem.intervals();
    let s = problem.segment_intervals.len();
    let lay = Layout { nx, nu, n, s };
    let seg_of = problem.segment_of();
    let gate_nodes = problem.gate_nodes();
    let x_scale = model.state_scale();
    let u_scale = model.input_scale();
    let input_set = model.input_set();
    let (u_lo, u_hi) = match &input_set {
        InputSet::Box { lo, hi } => (lo.clone(), hi.clone()),
        InputSet::Ball { radius } => (vec![-radius; nu], vec![*radius; nu]),
    };
    let mut w = settings.defect_weight;
    let dt_sigma = settings.dt_scale_s;
    let mut accepted_durations: Vec<f64> = Vec::new();
    let mut traj = init.clone();
    let (mut def_sum, mut def_max) = defects(model, problem, &traj, &seg_of, &x_scale)?;
    let mut merit = traj.duration_s(problem) + w * def_sum;
    let mut rho = settings.rho_init;
    let mut report = ScpReport {
        status: "iteration limit".into(),
        iterations: 0,
        accepted: 0,
        solver_iterations: 0,
        max_defect: def_max,
        duration_s: traj.duration_s(problem),
    };
    let mut lins: Option<Vec<Lin>> = None;
    for it in 0..settings.max_iterations {
        report.iterations = it + 1;
        if lins.is_none() {
            let l: Vec<Result<Lin>> = (0..n)
                .into_par_iter()
                .map(|k| {
                    linearise(
                        model,
                        &traj.x[k],
                        &traj.u[k],
                        traj.dt_s[seg_of[k]],
                        &u_lo,
                        &u_hi,
                    )
                })
                .collect();
            lins = Some(l.into_iter().collect::<Result<Vec<_>>>()?);
        }
        let lin = lins.as_deref().unwrap_or(&[]);

        // Decision vector z = z̄ + σ∘y: the sub-problem is posed in the
        // scaled step y (slacks: z̄ = 0, σ = 1), which keeps the proximal
        // term ρ/2·‖y‖² well conditioned whatever ρ.
        let nz = lay.len();
        let mut zbar = vec![0.0; nz];
        let mut sigma = vec![1.0; nz];
        for k in 0..=n {
            for r in 0..nx {
                zbar[lay.x(k) + r] = traj.x[k][r];
                sigma[lay.x(k) + r] = x_scale[r];
            }
        }
        for k in 0..n {
            for r in 0..nu {
                zbar[lay.u(k) + r] = traj.u[k][r];
                sigma[lay.u(k) + r] = u_scale[r];
            }
        }
        for j in 0..s {
            zbar[lay.dt(j)] = traj.dt_s[j];
            sigma[lay.dt(j)] = dt_sigma;
        }
        // Objective c·z: time + w·slacks.
        let mut c = vec![0.0; nz];
        for (j, &nj) in problem.segment_intervals.iter().enumerate() {
            c[lay.dt(j)] += nj as f64;
        }
        for k in 0..n {
            for r in 0..nx {
                c[lay.slack(k) + r] = w / x_scale[r];
                c[lay.slack(k) + nx + r] = w / x_scale[r];
            }
        }
        let q: Vec<f64> = c.iter().zip(&sigma).map(|(c, s)| c * s).collect();
        let slack0 = lay.slack(0);
        let p_diag: Vec<f64> = (0..nz)
            .map(|i| if i < slack0 { rho } else { 0.0 })
            .collect();
        let p = CscMatrix::new_from_triplets(nz, nz, (0..nz).collect(), (0..nz).collect(), p_diag);

        // Equalities.
        let mut eq = Rows::default();
        for r in 0..nx {
            eq.row(&[(lay.x(0) + r, 1.0)], problem.x_start[r]);
        }
        for k in 0..n {
            let l = &lin[k];
            let j = seg_of[k];
            for r in 0..nx {
                let mut e: Vec<(usize, f64)> = Vec::with_capacity(nx + nu + 4);
                e.push((lay.x(k + 1) + r, 1.0));
                let mut rhs = l.f[r];
                for c in 0..nx {
                    let a = l.a[c * nx + r];
                    e.push((lay.x(k) + c, -a));
                    rhs -= a * traj.x[k][c];
                }
                for c in 0..nu {
                    let b = l.b[c * nx + r];
                    e.push((lay.u(k) + c, -b));
                    rhs -= b * traj.u[k][c];
                }
                e.push((lay.dt(j), -l.c[r]));
                rhs -= l.c[r] * traj.dt_s[j];
                e.push((lay.slack(k) + r, -1.0));
                e.push((lay.slack(k) + nx + r, 1.0));
                eq.row(&e, rhs);
            }
        }
        for (g, &node) in problem.gates.iter().zip(&gate_nodes) {
            let e: Vec<(usize, f64)> = (0..3).map(|i| (lay.x(node) + i, g.normal[i])).collect();
            eq.row(&e, dot(g.normal, g.center_m));
        }

        // Inequalities `a·z ≤ b`.
        let mut ineq = Rows::default();
        for k in 0..n {
            for r in 0..2 * nx {
                ineq.row(&[(lay.slack(k) + r, -1.0)], 0.0);
            }
        }
        let vi = model.vel_index();
        for (g, &node) in problem.gates.iter().zip(&gate_nodes) {
            for axis in [g.axis_y, g.axis_z] {
                let c = dot(axis, g.center_m);
                let e: Vec<(usize, f64)> = (0..3).map(|i| (lay.x(node) + i, axis[i])).collect();
                ineq.row(&e, c + g.half_m);
                let e: Vec<(usize, f64)> = (0..3).map(|i| (lay.x(node) + i, -axis[i])).collect();
                ineq.row(&e, -c + g.half_m);
            }
            let e: Vec<(usize, f64)> = (0..3)
                .map(|i| (lay.x(node) + vi + i, -g.normal[i]))
                .collect();
            ineq.row(&e, -g.min_speed_m_s);
        }
        let bounds = model.state_bounds();
        for k in 1..=n {
            for i in 0..3 {
                ineq.row(&[(lay.x(k) + i, 1.0)], problem.pos_hi_m[i]);
                ineq.row(&[(lay.x(k) + i, -1.0)], -problem.pos_lo_m[i]);
            }
            for &(i, lo, hi) in &bounds {
                ineq.row(&[(lay.x(k) + i, 1.0)], hi);
                ineq.row(&[(lay.x(k) + i, -1.0)], -lo);
            }
        }
        if let InputSet::Box { lo, hi } = &input_set {
            for k in 0..n {
                for i in 0..nu {
                    ineq.row(&[(lay.u(k) + i, 1.0)], hi[i]);
                    ineq.row(&[(lay.u(k) + i, -1.0)], -lo[i]);
                }
            }
        }
        for j in 0..s {
            ineq.row(&[(lay.dt(j), 1.0)], problem.dt_bounds_s.1);
            ineq.row(&[(lay.dt(j), -1.0)], -problem.dt_bounds_s.0);
        }
        for ko in &problem.keep_out {
            let e: Vec<(usize, f64)> = (0..3)
                .map(|i| (lay.x(ko.node) + i, -ko.normal[i]))
                .collect();
            ineq.row(&e, -ko.offset_m);
        }
        // Second-order cones `(r, u) ∈ SOC`: rows `[0; −I]`, b = `[r; 0]`.
        let mut soc = Rows::default();
        let mut cones_soc = 0;
        if let InputSet::Ball { radius } = &input_set {
            for k in 0..n {
                soc.row(&[], *radius);
                for i in 0..nu {
                    soc.row(&[(lay.u(k) + i, -1.0)], 0.0);
                }
                cones_soc += 1;
            }
        }
        let (m_eq, m_in, m_soc) = (eq.b.len(), ineq.b.len(), soc.b.len());
        let mut ai = eq.i;
        let mut aj = eq.j;
        let mut av = eq.v;
        ai.extend(ineq.i.iter().map(|r| r + m_eq));
        aj.extend(ineq.j);
        av.extend(ineq.v);
        ai.extend(soc.i.iter().map(|r| r + m_eq + m_in));
        aj.extend(soc.j);
        av.extend(soc.v);
        let mut b = eq.b;
        b.extend(ineq.b);
        b.extend(soc.b);
        for t in 0..av.len() {
            b[ai[t]] -= av[t] * zbar[aj[t]];
            av[t] *= sigma[aj[t]];
        }
        let a = CscMatrix::new_from_triplets(m_eq + m_in + m_soc, nz, ai, aj, av);
        let mut cones = vec![
            SupportedConeT::ZeroConeT(m_eq),
            SupportedConeT::NonnegativeConeT(m_in),
        ];
        cones.extend((0..cones_soc).map(|_| SupportedConeT::SecondOrderConeT(nu + 1)));
        let cl_settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(200)
            .build()
            .map_err(|e| PlannerError::Solver {
                model: model.name(),
                iteration: it,
                status: format!("settings: {e:?}"),
            })?;
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, cl_settings).map_err(|e| {
            PlannerError::Solver {
                model: model.name(),
                iteration: it,
                status: format!("set-up: {e:?}"),
            }
        })?;
        solver.solve();
        let sol = &solver.solution;
        if std::env::var_os("RACE_PLANNER_TRACE").is_some() && it == 0 {
            let bad_b = b.iter().filter(|v| !v.is_finite()).count();
            let bad_a = a.nzval.iter().filter(|v| !v.is_finite()).count();
            let bad_q = q.iter().filter(|v| !v.is_finite()).count();
            let max_a = a.nzval.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let max_b = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            eprintln!(
                "sub-problem: {} rows, {} cols, non-finite b {bad_b} A {bad_a} q {bad_q}, max |A| {max_a:.3e}, max |b| {max_b:.3e}, status {:?}",
                b.len(),
                nz,
                sol.status
            );
        }
        report.solver_iterations += sol.iterations as u64;
        if !matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) {
            return Err(PlannerError::Solver {
                model: model.name(),
                iteration: it,
                status: format!("{:?}", sol.status),
            });
        }
        let z: Vec<f64> = (0..nz).map(|i| zbar[i] + sigma[i] * sol.x[i]).collect();
        let cand = Trajectory {
            x: (0..=n)
                .map(|k| z[lay.x(k)..lay.x(k) + nx].to_vec())
                .collect(),
            u: (0..n)
                .map(|k| z[lay.u(k)..lay.u(k) + nu].to_vec())
                .collect(),
            dt_s: (0..s).map(|j| z[lay.dt(j)]).collect(),
        };
        let slack_sum: f64 = (0..n)
            .map(|k| {
                (0..2 * nx)
                    .map(|r| z[lay.slack(k) + r].max(0.0) / x_scale[r % nx])
                    .sum::<f64>()
            })
            .sum();
        let predicted = cand.duration_s(problem) + w * slack_sum;
        let pred_decrease = merit - predicted;
        let (c_sum, c_max) = defects(model, problem, &cand, &seg_of, &x_scale)?;
        let c_merit = cand.duration_s(problem) + w * c_sum;
        let actual = merit - c_merit;
        if it == 0 {
            // The first sub-problem projects the initial guess onto the
            // hard constraints (gates, box, inputs, keep-outs): accept it
            // whatever the merit says.
            traj = cand;
            merit = c_merit;
            def_sum = c_sum;
            def_max = c_max;
            lins = None;
            report.accepted += 1;
            accepted_durations.push(traj.duration_s(problem));
            continue;
        }
        // Stationary: the model predicts no gain, or the lap time moved by
        // less than `stall_rel_tol` over the last `stall_window` accepted
        // steps.
        let window = settings.stall_window;
        let stalled = accepted_durations.len() > window && {
            let then = accepted_durations[accepted_durations.len() - 1 - window];
            let now = traj.duration_s(problem);
            (then - now).abs() <= settings.stall_rel_tol * now
        };
        if pred_decrease.abs() < settings.decrease_tol_s || stalled {
            if def_max < settings.defect_tol {
                report.status = "converged".into();
                break;
            }
            if pred_decrease.abs() < settings.decrease_tol_s && w < 1e4 {
                // Stationary with the dynamics violated: the penalty is
                // too weak to be exact; strengthen it.
                w *= 4.0;
                merit = traj.duration_s(problem) + w * def_sum;
                continue;
            }
        }
        let ratio = if pred_decrease > 0.0 {
            actual / pred_decrease
        } else {
            -1.0
        };
        if std::env::var_os("RACE_PLANNER_TRACE").is_some() {
            eprintln!(
                "{} it {it}: T {:.4} -> {:.4}, defect max {def_max:.2e} -> {c_max:.2e}, merit {merit:.4} pred {predicted:.4} actual {c_merit:.4}, ratio {ratio:.3}, rho {rho:.2e}",
                model.name(),
                traj.duration_s(problem),
                cand.duration_s(problem),
            );
        }
        if ratio > 0.1 || (pred_decrease.abs() < settings.decrease_tol_s && c_max < def_max) {
            traj = cand;
            merit = c_merit;
            def_sum = c_sum;
            def_max = c_max;
            lins = None;
            report.accepted += 1;
            accepted_durations.push(traj.duration_s(problem));
            if ratio > 0.25 {
                rho = (rho * 0.5).max(1e-6);
            }
        } else {
            rho = (rho * 4.0).min(1e9);
            if rho >= 1e9 {
                report.status = "trust region collapsed".into();
                break;
            }
        }
    }
    report.max_defect = def_max;
    report.duration_s = traj.duration_s(problem);
    if def_max > settings.defect_tol * 10.0 {
        return Err(PlannerError::NotConverged {
            model: model.name(),
            iterations: report.iterations,
            defect: def_max,
            tolerance: settings.defect_tol,
        });
    }
    Ok((traj, report))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
