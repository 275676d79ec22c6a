//! Differential inverse kinematics as one QP per control step (clarabel).
//!
//! # The QP
//!
//! The variable is `Δq`, the joint **displacement** over one step of length `dt` (rad or m),
//! restricted to the chosen configuration indices. Every term is written in displacement
//! units, so no term mixes velocities with displacements:
//!
//! ```text
//! minimise   Σ_tasks ‖W^½ (J Δq − k e)‖²  +  w_p ‖Δq − k_p (q_p − q)‖²  +  λ ‖Δq‖²
//! subject to lb ≤ Δq ≤ ub
//!            −∇d_c · Δq ≤ ξ dt (d_c − d_s) / (d_i − d_s)      for each close pair c
//! ```
//!
//! - **Frame task** ([`FrameTask`]): `e` is the 6D pose error in the target's axes (as in pose
//!   IK), `J` the frame Jacobian in the same axes, `W` per-axis weights (zero frees an axis),
//!   `k ∈ (0, 1]` the fraction of the error to remove this step.
//! - **Posture task** ([`PostureTask`]) pulls towards `q_p` with weight `w_p` and gain `k_p`;
//!   **damping** `λ` regularises.
//! - **Box** `lb, ub` per joint is the intersection of: position limits with a gain
//!   `α (q_lo − q) ≤ Δq ≤ α (q_hi − q)` (`α = 1` allows reaching the limit in one step);
//!   velocity `|Δq| ≤ v_max dt`; acceleration given the previous velocity
//!   `|Δq/dt − v_prev| ≤ a_max dt`. With acceleration limits the position bound is also
//!   braking-aware: after the step the joint must still be able to stop before the limit,
//!   `Δq ≤ −c + sqrt(c² + 2 c (q_hi − q))` with `c = a_max dt²` (and likewise below). When
//!   acceleration and position bounds still conflict (a state already too fast), the
//!   acceleration bound wins: the box collapses to the admissible displacement closest to the
//!   position-feasible interval (the hardest possible braking).
//! - **Collision avoidance** (velocity damper, Faverjon & Tournassoud): for every pair closer
//!   than the influence distance `d_i`, the distance may shrink at most at the rate
//!   `ξ (d − d_s)/(d_i − d_s)` (m/s), reaching zero at the safety distance `d_s`. With the
//!   witness points `p_a, p_b` and the unit normal `n` from `a` to `b`,
//!   `∇d · Δq = nᵀ (J_b(p_b) − J_a(p_a)) Δq` (`J_b = 0` for the scene).
//!
//! # Solver re-use and failures
//!
//! The clarabel solver is built once with a fixed sparsity pattern (box rows plus
//! `max_collision_rows` dense rows; unused rows are `0 ≤ 1`), presolve and equilibration off,
//! and only its data are updated afterwards. A solution is accepted when clarabel reports it
//! solved (also at reduced accuracy or at the iteration limit) **and** it satisfies every row
//! within `1e-7`. Otherwise the step falls back to the braking step `clamp(0, lb, ub)`, and
//! [`StepStatus::Fallback`] says why.

use astra_robots::{JacobianFrame, KinematicsData, LinkId, RobotModel, frame_jacobian};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use nalgebra::{IsometryMatrix3, Matrix6xX, Vector3};

use crate::collision::{Body, CollisionChecker, CollisionData, Proximity};
use crate::ik::{IkError, pose_error};

/// Track a frame's pose.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTask {
    /// The frame (e.g. the TCP).
    pub frame: LinkId,
    /// `X_WF` to reach.
    pub target: IsometryMatrix3<f64>,
    /// Weights of `[x, y, z, rx, ry, rz]` in the target's axes.
    pub weights: [f64; 6],
    /// Fraction of the error removed per step, in `(0, 1]`.
    pub gain: f64,
}

/// Pull towards a posture.
#[derive(Debug, Clone, PartialEq)]
pub struct PostureTask {
    /// Full configuration to pull towards.
    pub target: Vec<f64>,
    /// Weight relative to the frame tasks.
    pub weight: f64,
    /// Fraction of the difference removed per step.
    pub gain: f64,
}

/// Acceleration limits given the velocity of the previous step.
#[derive(Debug, Clone, PartialEq)]
pub struct AccelerationLimit {
    /// Joint velocities of the previous step (full configuration length).
    pub previous_velocity: Vec<f64>,
    /// Scale on the model's acceleration limits, in `(0, 1]`.
    pub scale: f64,
}

/// Velocity-damper collision avoidance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollisionAvoidance {
    /// `d_s` (m): the distance never to go below.
    pub safety_distance: f64,
    /// `d_i` (m): pairs farther than this are ignored.
    pub influence_distance: f64,
    /// `ξ` (m/s): the approach speed allowed at the influence distance.
    pub gain: f64,
}

impl Default for CollisionAvoidance {
    fn default() -> Self {
        Self {
            safety_distance: 0.005,
            influence_distance: 0.05,
            gain: 0.5,
        }
    }
}

/// The limits of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepLimits {
    /// `α` of the position limits (`None`: ignore position limits).
    pub position_gain: Option<f64>,
    /// Scale on the model's velocity limits (`None`: ignore).
    pub velocity_scale: Option<f64>,
    /// Acceleration limits (`None`: ignore).
    pub acceleration: Option<AccelerationLimit>,
    /// Collision avoidance (needs a checker in [`DiffIk::step`]).
    pub collision: Option<CollisionAvoidance>,
}

impl Default for StepLimits {
    fn default() -> Self {
        Self {
            position_gain: Some(1.0),
            velocity_scale: Some(1.0),
            acceleration: None,
            collision: None,
        }
    }
}

/// Why a step fell back to braking.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FallbackReason {
    /// clarabel found the constraints infeasible.
    Infeasible,
    /// clarabel stopped without a usable answer (iteration limit, numerical trouble).
    NotSolved,
    /// clarabel's answer violated a constraint by more than the tolerance.
    ConstraintViolated,
}

/// How a step was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepStatus {
    /// The QP's solution.
    Solved {
        /// clarabel iterations.
        iterations: u32,
        /// Collision rows used.
        collision_rows: usize,
    },
    /// The braking step `clamp(0, lb, ub)`.
    Fallback(FallbackReason),
}

/// Differential IK over chosen configuration indices; holds the QP solver between steps.
pub struct DiffIk {
    model: RobotModel,
    dofs: Vec<usize>,
    max_rows: usize,
    kin: KinematicsData,
    jac: Matrix6xX<f64>,
    jac_b: Matrix6xX<f64>,
    prox: Vec<Proximity>,
    h: Vec<f64>,
    g: Vec<f64>,
    lb: Vec<f64>,
    ub: Vec<f64>,
    rows: Vec<f64>,
    rhs: Vec<f64>,
    p_nz: Vec<f64>,
    a_nz: Vec<f64>,
    b: Vec<f64>,
    q_lin: Vec<f64>,
    x: Vec<f64>,
    solver: Option<DefaultSolver<f64>>,
    builds: usize,
}

impl std::fmt::Debug for DiffIk {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DiffIk")
            .field("dofs", &self.dofs)
            .field("max_collision_rows", &self.max_rows)
            .field("solver_builds", &self.builds)
            .finish()
    }
}

impl DiffIk {
    /// Differential IK moving the configuration indices `dofs`, with room for
    /// `max_collision_rows` collision constraints (the closest pairs are kept).
    pub fn new(model: &RobotModel, dofs: &[usize], max_collision_rows: usize) -> Self {
        let n = dofs.len();
        Self {
            model: model.clone(),
            dofs: dofs.to_vec(),
            max_rows: max_collision_rows,
            kin: KinematicsData::new(model),
            jac: Matrix6xX::zeros(model.nq()),
            jac_b: Matrix6xX::zeros(model.nq()),
            prox: Vec::with_capacity(64),
            h: vec![0.0; n * n],
            g: vec![0.0; n],
            lb: vec![0.0; n],
            ub: vec![0.0; n],
            rows: vec![0.0; max_collision_rows * n],
            rhs: vec![1.0; max_collision_rows],
            p_nz: Vec::with_capacity(n * (n + 1) / 2),
            a_nz: Vec::with_capacity(n * (2 + max_collision_rows)),
            b: vec![0.0; 2 * n + max_collision_rows],
            q_lin: vec![0.0; n],
            x: vec![0.0; n],
            solver: None,
            builds: 0,
        }
    }

    /// Differential IK for the chain from the root to `frame`, with 16 collision rows.
    ///
    /// ```
    /// use astra_control::diffik::{DiffIk, FrameTask, StepLimits, StepStatus};
    /// let panda = astra_robots::panda();
    /// let mut ik = DiffIk::for_frame(&panda, "panda_hand_tcp")?;
    /// let mut q = panda.configuration("ready").unwrap().to_vec();
    /// let tcp = panda.tcp().unwrap();
    /// let mut kin = astra_robots::KinematicsData::new(&panda);
    /// let mut target = astra_robots::frame_pose(&panda, &mut kin, &q, tcp)?;
    /// target.translation.vector.x += 0.05;
    /// let task = FrameTask { frame: tcp, target, weights: [1.0; 6], gain: 0.5 };
    /// let mut dq = vec![0.0; panda.nq()];
    /// for _ in 0..200 {
    ///     let status = ik.step(&q, 0.01, &[task.clone()], None, 1e-6, &StepLimits::default(), None, &mut dq)?;
    ///     assert!(matches!(status, StepStatus::Solved { .. }));
    ///     for (qi, d) in q.iter_mut().zip(&dq) { *qi += d; }
    /// }
    /// let reached = astra_robots::frame_pose(&panda, &mut kin, &q, tcp)?;
    /// assert!((reached.translation.vector - target.translation.vector).norm() < 1e-6);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn for_frame(model: &RobotModel, frame: &str) -> Result<Self, IkError> {
        let root = model.link(model.root()).name.clone();
        let chain = model
            .chain(&root, frame)
            .map_err(|_| IkError::UnknownFrame(frame.to_string()))?;
        Ok(Self::new(model, &chain.dofs, 16))
    }

    /// The configuration indices it moves.
    pub fn dofs(&self) -> &[usize] {
        &self.dofs
    }

    /// How many times the clarabel solver was built (once, unless the problem shape changed).
    pub fn solver_builds(&self) -> usize {
        self.builds
    }

    /// The box bounds of the last step (per moved joint): `(lb, ub)`.
    pub fn last_bounds(&self) -> (&[f64], &[f64]) {
        (&self.lb, &self.ub)
    }

    /// One step from `q` over `dt` seconds: writes the displacement into `dq` (full
    /// configuration length; zero outside [`DiffIk::dofs`]).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        q: &[f64],
        dt: f64,
        tasks: &[FrameTask],
        posture: Option<&PostureTask>,
        damping: f64,
        limits: &StepLimits,
        collision: Option<(&CollisionChecker, &mut CollisionData)>,
        dq: &mut [f64],
    ) -> Result<StepStatus, IkError> {
        let n = self.dofs.len();
        let nq = self.model.nq();
        if dq.len() != nq {
            return Err(IkError::Seed(
                astra_robots::KinematicsError::WrongDimension {
                    expected: nq,
                    got: dq.len(),
                },
            ));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(IkError::InvalidStep(format!(
                "dt must be positive, got {dt}"
            )));
        }
        // Objective: H = Σ JᵀWJ + w_p I + λI, g = Σ JᵀW k e + w_p k_p (q_p − q).
        self.h.fill(0.0);
        self.g.fill(0.0);
        for t in tasks {
            if t.target.translation.vector.iter().any(|v| !v.is_finite())
                || t.target.rotation.matrix().iter().any(|v| !v.is_finite())
            {
                return Err(IkError::NonFiniteTarget);
            }
            let x = frame_jacobian(
                &self.model,
                &mut self.kin,
                q,
                t.frame,
                JacobianFrame::WorldAligned,
                &mut self.jac,
            )?;
            let e = pose_error(&x, &t.target);
            let rt = t.target.rotation.inverse();
            // Rows of the weighted Jacobian in the target's axes, per moved joint.
            let mut jw = [[0.0; 6]; 32];
            if n > jw.len() {
                return Err(IkError::InvalidStep(format!(
                    "at most {} joints per differential-IK problem, got {n}",
                    jw.len()
                )));
            }
            for (k, &d) in self.dofs.iter().enumerate() {
                let c = self.jac.column(d);
                let lin = rt * Vector3::new(c[0], c[1], c[2]);
                let ang = rt * Vector3::new(c[3], c[4], c[5]);
                for r in 0..3 {
                    jw[k][r] = lin[r];
                    jw[k][r + 3] = ang[r];
                }
            }
            for a in 0..n {
                for r in 0..6 {
                    self.g[a] += t.weights[r] * jw[a][r] * t.gain * e[r];
                }
                for b in a..n {
                    let s: f64 = (0..6).map(|r| t.weights[r] * jw[a][r] * jw[b][r]).sum();
                    self.h[a * n + b] += s;
                }
            }
        }
        for (k, &d) in self.dofs.iter().enumerate() {
            self.h[k * n + k] += damping;
            if let Some(p) = posture {
                self.h[k * n + k] += p.weight;
                self.g[k] += p.weight * p.gain * (p.target[d] - q[d]);
            }
        }
        // Box bounds.
        for (k, &d) in self.dofs.iter().enumerate() {
            let l = self.model.dof_limits(d);
            let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
            if let Some(alpha) = limits.position_gain {
                lo = lo.max(alpha * (l.lower - q[d]));
                hi = hi.min(alpha * (l.upper - q[d]));
            }
            if let Some(s) = limits.velocity_scale {
                lo = lo.max(-l.velocity * s * dt);
                hi = hi.min(l.velocity * s * dt);
            }
            if let Some(acc) = &limits.acceleration
                && let Some(a_max) = l.acceleration
            {
                if limits.position_gain.is_some() {
                    // Braking-aware position limits: after this step the joint must still be
                    // able to stop before its limit at the acceleration bound. Decelerating by
                    // `c = a dt²` per step from a displacement `x` covers at most
                    // `x + x²/(2c)`, so `x ≤ −c + sqrt(c² + 2 c d)` for a distance `d` left.
                    let c = a_max * acc.scale * dt * dt;
                    let reach = |d: f64| -c + (c * c + 2.0 * c * d.max(0.0)).sqrt();
                    hi = hi.min(reach(l.upper - q[d]));
                    lo = lo.max(-reach(q[d] - l.lower));
                }
                let v = acc.previous_velocity[d];
                let (alo, ahi) = (
                    (v - a_max * acc.scale * dt) * dt,
                    (v + a_max * acc.scale * dt) * dt,
                );
                if alo > hi {
                    lo = alo;
                    hi = alo;
                } else if ahi < lo {
                    lo = ahi;
                    hi = ahi;
                } else {
                    lo = lo.max(alo);
                    hi = hi.min(ahi);
                }
            }
            if lo > hi {
                // Position and velocity bounds disagree only when q is outside its limits:
                // move back towards the limits as fast as allowed.
                let mid = 0.5 * (lo + hi);
                lo = mid;
                hi = mid;
            }
            // Keep the data finite (clarabel presolve stays off, but infinities would still
            // poison the KKT system).
            self.lb[k] = lo.max(-1e3);
            self.ub[k] = hi.min(1e3);
        }
        // Collision rows.
        self.rows.fill(0.0);
        self.rhs.fill(1.0);
        let mut used = 0;
        if let (Some(ca), Some((checker, data))) = (limits.collision, collision) {
            checker.constraint_proximities(data, q, ca.influence_distance, &mut self.prox)?;
            self.prox.sort_by(|a, b| a.distance.total_cmp(&b.distance));
            let span = (ca.influence_distance - ca.safety_distance).max(1e-9);
            for p in self.prox.iter().take(self.max_rows) {
                // ∇d = nᵀ (J_b(p_b) − J_a(p_a)).
                let grad = &mut self.rows[used * n..(used + 1) * n];
                if let Some(la) = checker.body_link(p.a) {
                    point_jacobian_dot(
                        &self.model,
                        &mut self.kin,
                        &mut self.jac,
                        q,
                        la,
                        &p.point_a,
                        &p.normal,
                        &self.dofs,
                        -1.0,
                        grad,
                    )?;
                }
                if let Body::Link(_) | Body::Attached(_) = p.b
                    && let Some(lb) = checker.body_link(p.b)
                {
                    point_jacobian_dot(
                        &self.model,
                        &mut self.kin,
                        &mut self.jac_b,
                        q,
                        lb,
                        &p.point_b,
                        &p.normal,
                        &self.dofs,
                        1.0,
                        grad,
                    )?;
                }
                // Row: −∇d · Δq ≤ ξ dt (d − d_s)/(d_i − d_s).
                for v in grad.iter_mut() {
                    *v = -*v;
                }
                self.rhs[used] = ca.gain * dt * (p.distance - ca.safety_distance) / span;
                used += 1;
            }
        }
        let status = self.solve(n, used);
        for v in dq.iter_mut() {
            *v = 0.0;
        }
        match status {
            Ok(iterations) => {
                for (k, &d) in self.dofs.iter().enumerate() {
                    dq[d] = self.x[k];
                }
                Ok(StepStatus::Solved {
                    iterations,
                    collision_rows: used,
                })
            }
            Err(reason) => {
                for (k, &d) in self.dofs.iter().enumerate() {
                    dq[d] = 0.0f64.clamp(self.lb[k], self.ub[k]);
                }
                Ok(StepStatus::Fallback(reason))
            }
        }
    }

    /// Assembles the clarabel data in the fixed pattern and solves.
    fn solve(&mut self, n: usize, used: usize) -> Result<u32, FallbackReason> {
        let m = 2 * n + self.max_rows;
        // P: upper triangle, column by column.
        self.p_nz.clear();
        for j in 0..n {
            for i in 0..=j {
                self.p_nz.push(self.h[i * n + j]);
            }
        }
        // A: per column j, row j (+1), row n + j (−1), then every collision row.
        self.a_nz.clear();
        for j in 0..n {
            self.a_nz.push(1.0);
            self.a_nz.push(-1.0);
            for r in 0..self.max_rows {
                self.a_nz.push(self.rows[r * n + j]);
            }
        }
        for k in 0..n {
            self.b[k] = self.ub[k];
            self.b[n + k] = -self.lb[k];
            self.q_lin[k] = -self.g[k];
        }
        self.b[2 * n..].copy_from_slice(&self.rhs);
        let solver = match &mut self.solver {
            Some(s) => {
                let ok = s.update_P(&self.p_nz).is_ok()
                    && s.update_q(&self.q_lin).is_ok()
                    && s.update_A(&self.a_nz).is_ok()
                    && s.update_b(&self.b).is_ok();
                if !ok {
                    self.solver = None;
                    return self.solve(n, used);
                }
                s
            }
            None => {
                let mut colptr = vec![0];
                let mut rowval = Vec::new();
                for j in 0..n {
                    for i in 0..=j {
                        rowval.push(i);
                    }
                    colptr.push(rowval.len());
                }
                let p = CscMatrix::new(n, n, colptr, rowval, self.p_nz.clone());
                let mut colptr = vec![0];
                let mut rowval = Vec::new();
                for j in 0..n {
                    rowval.push(j);
                    rowval.push(n + j);
                    for r in 0..self.max_rows {
                        rowval.push(2 * n + r);
                    }
                    colptr.push(rowval.len());
                }
                let a = CscMatrix::new(m, n, colptr, rowval, self.a_nz.clone());
                let settings = DefaultSettings {
                    verbose: false,
                    presolve_enable: false,
                    equilibrate_enable: false,
                    input_sparse_dropzeros: false,
                    max_iter: 50,
                    ..DefaultSettings::default()
                };
                let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(m)];
                let s = DefaultSolver::new(&p, &self.q_lin, &a, &self.b, &cones, settings)
                    .map_err(|_| FallbackReason::NotSolved)?;
                self.builds += 1;
                self.solver.insert(s)
            }
        };
        solver.solve();
        let sol = &solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved | SolverStatus::MaxIterations => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Err(FallbackReason::Infeasible);
            }
            _ => return Err(FallbackReason::NotSolved),
        }
        let x = &sol.x;
        const TOL: f64 = 1e-7;
        if x.iter().any(|v| !v.is_finite()) {
            return Err(FallbackReason::NotSolved);
        }
        let outside = x
            .iter()
            .zip(self.lb.iter().zip(&self.ub))
            .any(|(v, (lo, hi))| *v < lo - TOL || *v > hi + TOL);
        if outside {
            return Err(FallbackReason::ConstraintViolated);
        }
        for r in 0..used {
            let lhs: f64 = (0..n).map(|k| self.rows[r * n + k] * x[k]).sum();
            if lhs > self.rhs[r] + TOL {
                return Err(FallbackReason::ConstraintViolated);
            }
        }
        // Clip the accepted tolerance so that the box holds exactly.
        for (k, v) in x.iter().enumerate() {
            self.x[k] = v.clamp(self.lb[k], self.ub[k]);
        }
        Ok(sol.iterations)
    }
}

/// Adds `sign · nᵀ J_p` (the point Jacobian of `link` at `p`, world-aligned, restricted to
/// `dofs`) to `out`.
#[allow(clippy::too_many_arguments)]
fn point_jacobian_dot(
    model: &RobotModel,
    kin: &mut KinematicsData,
    jac: &mut Matrix6xX<f64>,
    q: &[f64],
    link: LinkId,
    p: &nalgebra::Point3<f64>,
    n: &Vector3<f64>,
    dofs: &[usize],
    sign: f64,
    out: &mut [f64],
) -> Result<(), IkError> {
    let x = frame_jacobian(model, kin, q, link, JacobianFrame::WorldAligned, jac)?;
    let r = p.coords - x.translation.vector;
    for (k, &d) in dofs.iter().enumerate() {
        let c = jac.column(d);
        let v = Vector3::new(c[0], c[1], c[2]) + Vector3::new(c[3], c[4], c[5]).cross(&r);
        out[k] += sign * n.dot(&v);
    }
    Ok(())
}
