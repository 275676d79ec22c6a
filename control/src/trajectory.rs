//! Jerk-limited joint trajectories: time-optimal motions between arbitrary states from
//! ruckig, held as exact piecewise-cubic polynomials, paths through via-points, analytic limit
//! checks.
//!
//! # Representation
//!
//! A [`JointTrajectory`] is a sequence of pieces on which every joint has constant jerk (the
//! shape of every ruckig profile): piece `k` starts at `t_k` with state `(q, q̇, q̈)` and jerk
//! `j`, so `q(t_k + τ) = q + q̇ τ + q̈ τ²/2 + j τ³/6`. Evaluation is a binary search and a
//! cubic; it allocates nothing.
//!
//! The official ruckig bindings expose a trajectory only through `at_time` (position,
//! velocity, acceleration). The pieces are recovered from it exactly: an interval is one
//! piece when the constant jerk implied by its end accelerations reproduces its end
//! velocities and positions (to 1e-9 relative); otherwise it is bisected, down to 0.1 µs (where
//! a phase switch left inside changes the acceleration by at most `j_max · 0.1 µs / 2` and is
//! averaged, never exceeding the limits). Adjacent pieces with equal jerks are merged.
//!
//! # Limits
//!
//! ruckig enforces velocity, acceleration and jerk limits; its Community version ignores
//! position limits (see the dependency notes), so [`JointTrajectory::limit_violations`] checks
//! every limit analytically per piece (position extrema where `q̇ = 0`, velocity extrema where
//! `q̈ = 0`) and generation reports position-limit violations as typed errors.

use astra_robots::RobotModel;
use ruckig::{
    ControlInterface, InputParameter, Result as RuckigResult, Ruckig, Synchronization, Trajectory,
};

/// A joint-space state: full configuration-length positions, velocities, accelerations.
#[derive(Debug, Clone, PartialEq)]
pub struct JointState {
    /// Positions.
    pub q: Vec<f64>,
    /// Velocities.
    pub qd: Vec<f64>,
    /// Accelerations.
    pub qdd: Vec<f64>,
}

impl JointState {
    /// A state at rest at `q`.
    pub fn at_rest(q: &[f64]) -> Self {
        Self {
            q: q.to_vec(),
            qd: vec![0.0; q.len()],
            qdd: vec![0.0; q.len()],
        }
    }
}

/// One evaluated point of a trajectory (full configuration length).
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryPoint {
    /// Time (s).
    pub t: f64,
    /// Positions.
    pub q: Vec<f64>,
    /// Velocities.
    pub qd: Vec<f64>,
    /// Accelerations.
    pub qdd: Vec<f64>,
    /// Jerks.
    pub jerk: Vec<f64>,
}

impl TrajectoryPoint {
    /// A zeroed point for `nq` joints.
    pub fn new(nq: usize) -> Self {
        Self {
            t: 0.0,
            q: vec![0.0; nq],
            qd: vec![0.0; nq],
            qdd: vec![0.0; nq],
            jerk: vec![0.0; nq],
        }
    }
}

/// Why ruckig refused a problem: its error results, by name (ruckig's `Result` codes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RuckigCode {
    /// An unclassified error (-1).
    Error,
    /// The input is invalid, e.g. a non-finite value or a negative limit (-100).
    InvalidInput,
    /// The trajectory would last longer than ruckig allows (-101).
    TrajectoryDuration,
    /// The positional limits cannot be kept (-102).
    PositionalLimits,
    /// A velocity, acceleration or jerk limit is zero (-104).
    ZeroLimits,
    /// The time-optimal profile of a degree of freedom could not be found (-110).
    ExecutionTimeCalculation,
    /// The degrees of freedom could not be synchronised (-111).
    SynchronizationCalculation,
}

impl RuckigCode {
    /// The code of an error result, `None` for `Working` and `Finished`.
    pub(crate) fn of(r: &RuckigResult) -> Option<Self> {
        Some(match r {
            RuckigResult::Working | RuckigResult::Finished => return None,
            RuckigResult::Error => Self::Error,
            RuckigResult::ErrorInvalidInput => Self::InvalidInput,
            RuckigResult::ErrorTrajectoryDuration => Self::TrajectoryDuration,
            RuckigResult::ErrorPositionalLimits => Self::PositionalLimits,
            RuckigResult::ErrorZeroLimits => Self::ZeroLimits,
            RuckigResult::ErrorExecutionTimeCalculation => Self::ExecutionTimeCalculation,
            RuckigResult::ErrorSynchronizationCalculation => Self::SynchronizationCalculation,
        })
    }

    /// ruckig's numeric code.
    pub fn code(self) -> i32 {
        match self {
            Self::Error => -1,
            Self::InvalidInput => -100,
            Self::TrajectoryDuration => -101,
            Self::PositionalLimits => -102,
            Self::ZeroLimits => -104,
            Self::ExecutionTimeCalculation => -110,
            Self::SynchronizationCalculation => -111,
        }
    }
}

impl std::fmt::Display for RuckigCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Error => "error",
            Self::InvalidInput => "invalid input",
            Self::TrajectoryDuration => "trajectory too long",
            Self::PositionalLimits => "positional limits cannot be kept",
            Self::ZeroLimits => "a zero limit",
            Self::ExecutionTimeCalculation => "no time-optimal profile found",
            Self::SynchronizationCalculation => "the joints could not be synchronised",
        })
    }
}

/// Which limit a [`LimitViolation`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitKind {
    /// Joint position.
    Position,
    /// Joint velocity.
    Velocity,
    /// Joint acceleration.
    Acceleration,
    /// Joint jerk.
    Jerk,
}

impl LimitKind {
    /// `position`, `velocity`, `acceleration` or `jerk`.
    pub fn as_str(self) -> &'static str {
        match self {
            LimitKind::Position => "position",
            LimitKind::Velocity => "velocity",
            LimitKind::Acceleration => "acceleration",
            LimitKind::Jerk => "jerk",
        }
    }
}

/// A limit exceeded somewhere on a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct LimitViolation {
    /// When (s).
    pub t: f64,
    /// Configuration index.
    pub joint: usize,
    /// Which limit.
    pub kind: LimitKind,
    /// The value there.
    pub value: f64,
    /// The limit it exceeds (the bound on the side it exceeds).
    pub limit: f64,
}

/// Errors of trajectory generation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// A joint lacks an acceleration or jerk limit (give them in the robot's sidecar).
    #[error("joint `{joint}` has no {which} limit; jerk-limited trajectories need one")]
    MissingLimit {
        /// The joint.
        joint: String,
        /// `acceleration` or `jerk`.
        which: &'static str,
    },
    /// A scale outside `(0, 1]`.
    #[error("limit scale {0} is not in (0, 1]")]
    Scale(f64),
    /// A state or waypoint of the wrong length.
    #[error("{what} has {got} values, the model has {expected}")]
    Dimension {
        /// Which input.
        what: &'static str,
        /// The model's configuration length.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A NaN or infinite input.
    #[error("{what} has a value that is not finite (joint {joint})")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Configuration index.
        joint: usize,
    },
    /// A state outside the limits it must respect.
    #[error("{what}: joint {joint} {} {value} is outside its limit {limit}", kind.as_str())]
    StateOutsideLimits {
        /// Which input.
        what: &'static str,
        /// Configuration index.
        joint: usize,
        /// Position, velocity or acceleration.
        kind: LimitKind,
        /// The value.
        value: f64,
        /// The limit.
        limit: f64,
    },
    /// ruckig refused the problem.
    #[error("ruckig failed{}: {code} (code {})", stage.map(|s| format!(" while {s}")).unwrap_or_default(), code.code())]
    Ruckig {
        /// What was being calculated, when not a plain motion (`braking`).
        stage: Option<&'static str>,
        /// ruckig's result code.
        code: RuckigCode,
    },
    /// The motion leaves the joint position limits (ruckig's Community version ignores
    /// them), e.g. when the start velocity cannot be braked in time.
    #[error(
        "the motion leaves the position limit of joint {joint} at t = {t:.4} s ({value:.4} beyond {limit:.4})"
    )]
    PositionLimit {
        /// Configuration index.
        joint: usize,
        /// When.
        t: f64,
        /// The value there.
        value: f64,
        /// The limit.
        limit: f64,
    },
}

/// A jerk-limited joint trajectory: exact piecewise-cubic polynomials (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajectory {
    nq: usize,
    /// The configuration indices that move; the others stay at `rest`.
    dofs: Vec<usize>,
    rest: Vec<f64>,
    /// Piece start times, plus the end time last (`pieces + 1` entries).
    times: Vec<f64>,
    /// Per piece, per moving joint: `[q, q̇, q̈, j]`.
    coeffs: Vec<[f64; 4]>,
}

impl JointTrajectory {
    /// Duration (s).
    pub fn duration(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// Configuration length.
    pub fn nq(&self) -> usize {
        self.nq
    }

    /// The configuration indices that move.
    pub fn dofs(&self) -> &[usize] {
        &self.dofs
    }

    /// Number of constant-jerk pieces.
    pub fn pieces(&self) -> usize {
        self.times.len().saturating_sub(1)
    }

    fn piece_at(&self, t: f64) -> usize {
        let n = self.pieces();
        if n == 0 {
            return 0;
        }
        // The last piece whose start is ≤ t.
        let k = self.times[..n].partition_point(|s| *s <= t);
        k.saturating_sub(1)
    }

    /// Evaluates the trajectory at `t` (clamped to `[0, duration]`) into `out`.
    pub fn sample_into(&self, t: f64, out: &mut TrajectoryPoint) {
        let t = t.clamp(0.0, self.duration());
        out.t = t;
        out.q.resize(self.nq, 0.0);
        out.qd.resize(self.nq, 0.0);
        out.qdd.resize(self.nq, 0.0);
        out.jerk.resize(self.nq, 0.0);
        out.q.copy_from_slice(&self.rest);
        out.qd.fill(0.0);
        out.qdd.fill(0.0);
        out.jerk.fill(0.0);
        if self.pieces() == 0 {
            return;
        }
        let k = self.piece_at(t);
        let tau = t - self.times[k];
        let n = self.dofs.len();
        for (i, &d) in self.dofs.iter().enumerate() {
            let [q, v, a, j] = self.coeffs[k * n + i];
            out.q[d] = q + tau * (v + tau * (a / 2.0 + tau * j / 6.0));
            out.qd[d] = v + tau * (a + tau * j / 2.0);
            out.qdd[d] = a + tau * j;
            out.jerk[d] = j;
        }
    }

    /// The point at `t` (allocates; see [`JointTrajectory::sample_into`]).
    pub fn at(&self, t: f64) -> TrajectoryPoint {
        let mut p = TrajectoryPoint::new(self.nq);
        self.sample_into(t, &mut p);
        p
    }

    /// Points every `dt` from 0 to the duration inclusive (the last one exactly at the end).
    pub fn samples(&self, dt: f64) -> Vec<TrajectoryPoint> {
        let t_end = self.duration();
        let steps = if dt > 0.0 {
            (t_end / dt - 1e-9).ceil().max(0.0) as usize
        } else {
            0
        };
        (0..=steps)
            .map(|k| self.at((k as f64 * dt).min(t_end)))
            .collect()
    }

    /// The state at the end.
    pub fn end_state(&self) -> JointState {
        let p = self.at(self.duration());
        JointState {
            q: p.q,
            qd: p.qd,
            qdd: p.qdd,
        }
    }

    /// Appends `next` (which must start where this ends) after this trajectory.
    pub fn append(&mut self, next: &JointTrajectory) {
        let offset = self.duration();
        // The end time is the next trajectory's start (a trajectory without pieces holds only
        // its end time).
        self.times.pop();
        for t in &next.times {
            self.times.push(offset + t);
        }
        self.coeffs.extend_from_slice(&next.coeffs);
    }

    /// Every exceeded limit of `limits`, found analytically per piece: position extrema where
    /// the velocity vanishes, velocity extrema where the acceleration vanishes, acceleration at
    /// the piece ends, jerk per piece. `tolerance` is relative (e.g. `1e-9`).
    pub fn limit_violations(
        &self,
        limits: &KinematicLimits,
        tolerance: f64,
    ) -> Vec<LimitViolation> {
        let mut out = Vec::new();
        let n = self.dofs.len();
        for k in 0..self.pieces() {
            let span = self.times[k + 1] - self.times[k];
            for (i, &d) in self.dofs.iter().enumerate() {
                let Some(li) = limits.dofs.iter().position(|x| *x == d) else {
                    continue;
                };
                let [q, v, a, j] = self.coeffs[k * n + i];
                let at = |tau: f64| {
                    (
                        q + tau * (v + tau * (a / 2.0 + tau * j / 6.0)),
                        v + tau * (a + tau * j / 2.0),
                        a + tau * j,
                    )
                };
                let t0 = self.times[k];
                // Candidate times: ends, q̇ = 0 roots, q̈ = 0 root.
                let mut cands = [0.0, span, f64::NAN, f64::NAN, f64::NAN];
                // q̇(τ) = v + a τ + j τ²/2 = 0.
                if j.abs() > 1e-12 {
                    let disc = a * a - 2.0 * j * v;
                    if disc >= 0.0 {
                        let s = disc.sqrt();
                        cands[2] = (-a + s) / j;
                        cands[3] = (-a - s) / j;
                    }
                    cands[4] = -a / j;
                } else if a.abs() > 1e-12 {
                    cands[2] = -v / a;
                }
                let mut check = |kind: LimitKind, value: f64, lo: f64, hi: f64, tau: f64| {
                    let tol_hi = hi.abs().max(1.0) * tolerance;
                    let tol_lo = lo.abs().max(1.0) * tolerance;
                    if value > hi + tol_hi || value < lo - tol_lo {
                        out.push(LimitViolation {
                            t: t0 + tau,
                            joint: d,
                            kind,
                            value,
                            limit: if value > hi { hi } else { lo },
                        });
                        true
                    } else {
                        false
                    }
                };
                let (lo, hi) = (limits.lower[li], limits.upper[li]);
                let (vm, am, jm) = (
                    limits.velocity[li],
                    limits.acceleration[li],
                    limits.jerk[li],
                );
                let mut reported = [false; 4];
                for tau in cands {
                    if !(tau.is_finite() && (0.0..=span).contains(&tau)) {
                        continue;
                    }
                    let (p, vel, acc) = at(tau);
                    if !reported[0] {
                        reported[0] = check(LimitKind::Position, p, lo, hi, tau);
                    }
                    if !reported[1] {
                        reported[1] = check(LimitKind::Velocity, vel, -vm, vm, tau);
                    }
                    if !reported[2] {
                        reported[2] = check(LimitKind::Acceleration, acc, -am, am, tau);
                    }
                }
                if !reported[3] {
                    check(LimitKind::Jerk, j, -jm, jm, 0.0);
                }
            }
        }
        out
    }
}

/// Velocity, acceleration, jerk and position limits of the moving joints, scaled.
#[derive(Debug, Clone, PartialEq)]
pub struct KinematicLimits {
    /// Configuration indices.
    pub dofs: Vec<usize>,
    /// Per index of `dofs`.
    pub velocity: Vec<f64>,
    /// Per index of `dofs`.
    pub acceleration: Vec<f64>,
    /// Per index of `dofs`.
    pub jerk: Vec<f64>,
    /// Per index of `dofs`.
    pub lower: Vec<f64>,
    /// Per index of `dofs`.
    pub upper: Vec<f64>,
}

impl KinematicLimits {
    /// The model's limits of `dofs` times `scale ∈ (0, 1]` (velocity, acceleration and jerk
    /// alike; positions unscaled).
    pub fn new(model: &RobotModel, dofs: &[usize], scale: f64) -> Result<Self, TrajectoryError> {
        if !(scale > 0.0 && scale <= 1.0) {
            return Err(TrajectoryError::Scale(scale));
        }
        let mut l = KinematicLimits {
            dofs: dofs.to_vec(),
            velocity: Vec::new(),
            acceleration: Vec::new(),
            jerk: Vec::new(),
            lower: Vec::new(),
            upper: Vec::new(),
        };
        let names = model.dof_names();
        for &d in dofs {
            let j = model.dof_limits(d);
            let missing = |which| TrajectoryError::MissingLimit {
                joint: names[d].to_string(),
                which,
            };
            l.velocity.push(j.velocity * scale);
            l.acceleration
                .push(j.acceleration.ok_or_else(|| missing("acceleration"))? * scale);
            l.jerk.push(j.jerk.ok_or_else(|| missing("jerk"))? * scale);
            l.lower.push(j.lower);
            l.upper.push(j.upper);
        }
        Ok(l)
    }

    /// The configuration indices of `model` that have acceleration and jerk limits (for the
    /// Panda: the seven arm joints; the fingers are driven separately).
    pub fn limited_dofs(model: &RobotModel) -> Vec<usize> {
        (0..model.nq())
            .filter(|&d| {
                let l = model.dof_limits(d);
                l.acceleration.is_some() && l.jerk.is_some()
            })
            .collect()
    }
}

/// Builds jerk-limited trajectories with ruckig (offline `calculate`).
pub struct TrajectoryGenerator {
    nq: usize,
    limits: KinematicLimits,
    ruckig: Ruckig,
    input: InputParameter,
    traj: Trajectory,
    /// One-DOF problems along straight lines.
    line_ruckig: Ruckig,
    line_input: InputParameter,
    line_traj: Trajectory,
}

impl std::fmt::Debug for TrajectoryGenerator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrajectoryGenerator")
            .field("limits", &self.limits)
            .finish()
    }
}

impl TrajectoryGenerator {
    /// A generator for the joints of `model` with acceleration and jerk limits, at `scale`.
    ///
    /// ```
    /// use astra_control::trajectory::{JointState, TrajectoryGenerator};
    /// let panda = astra_robots::panda();
    /// let mut generator = TrajectoryGenerator::new(&panda, 1.0)?;
    /// let start = JointState::at_rest(panda.configuration("ready").unwrap());
    /// let mut goal = start.clone();
    /// goal.q[0] += 1.0;
    /// let traj = generator.state_to_state(&start, &goal)?;
    /// let end = traj.at(traj.duration());
    /// assert!((end.q[0] - goal.q[0]).abs() < 1e-9 && end.qd[0].abs() < 1e-9);
    /// assert!(traj.limit_violations(generator.limits(), 1e-9).is_empty());
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(model: &RobotModel, scale: f64) -> Result<Self, TrajectoryError> {
        let dofs = KinematicLimits::limited_dofs(model);
        Self::with_limits(model.nq(), KinematicLimits::new(model, &dofs, scale)?)
    }

    /// A generator over explicit limits (configuration length `nq`).
    pub fn with_limits(nq: usize, limits: KinematicLimits) -> Result<Self, TrajectoryError> {
        let n = limits.dofs.len();
        let mut input = InputParameter::new(n);
        input.max_velocity = limits.velocity.clone();
        input.max_acceleration = limits.acceleration.clone();
        input.max_jerk = limits.jerk.clone();
        Ok(Self {
            nq,
            ruckig: Ruckig::new_direct_and_offline(n),
            traj: Trajectory::new_direct(n),
            input,
            limits,
            line_ruckig: Ruckig::new_direct_and_offline(1),
            line_input: InputParameter::new(1),
            line_traj: Trajectory::new_direct(1),
        })
    }

    /// The limits it plans with.
    pub fn limits(&self) -> &KinematicLimits {
        &self.limits
    }

    fn check_state(
        &self,
        what: &'static str,
        s: &JointState,
        full: bool,
    ) -> Result<(), TrajectoryError> {
        for v in [&s.q, &s.qd, &s.qdd] {
            if v.len() != self.nq {
                return Err(TrajectoryError::Dimension {
                    what,
                    expected: self.nq,
                    got: v.len(),
                });
            }
            if let Some(joint) = v.iter().position(|x| !x.is_finite()) {
                return Err(TrajectoryError::NonFinite { what, joint });
            }
        }
        for (i, &d) in self.limits.dofs.iter().enumerate() {
            let l = &self.limits;
            let tol = 1e-9;
            let out = |kind, value, limit| TrajectoryError::StateOutsideLimits {
                what,
                joint: d,
                kind,
                value,
                limit,
            };
            if s.q[d] < l.lower[i] - tol {
                return Err(out(LimitKind::Position, s.q[d], l.lower[i]));
            }
            if s.q[d] > l.upper[i] + tol {
                return Err(out(LimitKind::Position, s.q[d], l.upper[i]));
            }
            if full {
                if s.qd[d].abs() > l.velocity[i] * (1.0 + tol) {
                    return Err(out(LimitKind::Velocity, s.qd[d], l.velocity[i]));
                }
                if s.qdd[d].abs() > l.acceleration[i] * (1.0 + tol) {
                    return Err(out(LimitKind::Acceleration, s.qdd[d], l.acceleration[i]));
                }
            }
        }
        Ok(())
    }

    /// The time-optimal rest-to-rest motion along the straight joint-space line from `q0` to
    /// `q1`: `q(t) = q0 + s(t) (q1 − q0)` with `s` a one-DOF jerk-limited profile whose limits
    /// are the tightest of `v_i/|Δq_i|`, `a_i/|Δq_i|`, `j_i/|Δq_i|`. Straight segments are what
    /// the planner collision-checks.
    pub fn line(&mut self, q0: &[f64], q1: &[f64]) -> Result<JointTrajectory, TrajectoryError> {
        self.check_state("line start", &JointState::at_rest(q0), false)?;
        self.check_state("line end", &JointState::at_rest(q1), false)?;
        let dofs = self.limits.dofs.clone();
        let (mut vs, mut as_, mut js) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
        for (i, &d) in dofs.iter().enumerate() {
            let delta = (q1[d] - q0[d]).abs();
            if delta > 0.0 {
                vs = vs.min(self.limits.velocity[i] / delta);
                as_ = as_.min(self.limits.acceleration[i] / delta);
                js = js.min(self.limits.jerk[i] / delta);
            }
        }
        if !vs.is_finite() {
            return Ok(empty(self.nq, &dofs, q0));
        }
        self.line_input.current_position = vec![0.0];
        self.line_input.current_velocity = vec![0.0];
        self.line_input.current_acceleration = vec![0.0];
        self.line_input.target_position = vec![1.0];
        self.line_input.target_velocity = vec![0.0];
        self.line_input.target_acceleration = vec![0.0];
        self.line_input.max_velocity = vec![vs];
        self.line_input.max_acceleration = vec![as_];
        self.line_input.max_jerk = vec![js];
        let r = self
            .line_ruckig
            .calculate(&mut self.line_input, &mut self.line_traj);
        if let Some(code) = RuckigCode::of(&r) {
            return Err(TrajectoryError::Ruckig { stage: None, code });
        }
        let s = reconstruct(&self.line_traj, 1, &[0], &[0.0]);
        let n = dofs.len();
        let mut coeffs = Vec::with_capacity(s.coeffs.len() * n);
        for c in &s.coeffs {
            for &d in &dofs {
                let delta = q1[d] - q0[d];
                coeffs.push([
                    q0[d] + delta * c[0],
                    delta * c[1],
                    delta * c[2],
                    delta * c[3],
                ]);
            }
        }
        let mut rest = q0.to_vec();
        // The end is exactly q1 (s(T) = 1 up to rounding).
        for &d in &dofs {
            rest[d] = q0[d];
        }
        Ok(JointTrajectory {
            nq: self.nq,
            dofs,
            rest,
            times: s.times,
            coeffs,
        })
    }

    /// The time-optimal jerk-limited motion from `start` to `goal` (both full states; joints
    /// without jerk limits keep the start's positions). Rest-to-rest motions follow the
    /// straight joint-space line ([`TrajectoryGenerator::line`]); others are time
    /// synchronised. Fails with [`TrajectoryError::PositionLimit`] when the motion would
    /// leave the position limits.
    pub fn state_to_state(
        &mut self,
        start: &JointState,
        goal: &JointState,
    ) -> Result<JointTrajectory, TrajectoryError> {
        self.check_state("start state", start, true)?;
        self.check_state("goal state", goal, true)?;
        let dofs = &self.limits.dofs;
        let at_rest = |s: &JointState| dofs.iter().all(|&d| s.qd[d] == 0.0 && s.qdd[d] == 0.0);
        if at_rest(start) && at_rest(goal) {
            let mut line = self.line(&start.q, &goal.q)?;
            line.rest.clone_from(&start.q);
            return Ok(line);
        }
        let (dofs, input) = (&self.limits.dofs, &mut self.input);
        pick_into(&mut input.current_position, dofs, &start.q);
        pick_into(&mut input.current_velocity, dofs, &start.qd);
        pick_into(&mut input.current_acceleration, dofs, &start.qdd);
        pick_into(&mut input.target_position, dofs, &goal.q);
        pick_into(&mut input.target_velocity, dofs, &goal.qd);
        pick_into(&mut input.target_acceleration, dofs, &goal.qdd);
        input.synchronization = Synchronization::Time;
        input.control_interface = ControlInterface::Position;
        let r = self.ruckig.calculate(&mut self.input, &mut self.traj);
        self.finish(r, &self.limits.dofs, &start.q)
    }

    /// The pieces of the trajectory ruckig just calculated, or why there is none: ruckig's
    /// error, or a position limit the motion leaves (ruckig's Community version ignores them).
    fn finish(
        &self,
        r: RuckigResult,
        dofs: &[usize],
        rest: &[f64],
    ) -> Result<JointTrajectory, TrajectoryError> {
        if let Some(code) = RuckigCode::of(&r) {
            return Err(TrajectoryError::Ruckig { stage: None, code });
        }
        let traj = reconstruct(&self.traj, self.nq, dofs, rest);
        if let Some(v) = traj
            .limit_violations(&self.limits, 1e-9)
            .into_iter()
            .find(|v| v.kind == LimitKind::Position)
        {
            return Err(TrajectoryError::PositionLimit {
                joint: v.joint,
                t: v.t,
                value: v.value,
                limit: v.limit,
            });
        }
        Ok(traj)
    }

    /// The fastest jerk-limited stop from `start` (ruckig's velocity interface: target
    /// velocity and acceleration zero, time synchronised). Fails with
    /// [`TrajectoryError::PositionLimit`] when even the fastest stop leaves the limits.
    pub fn brake(&mut self, start: &JointState) -> Result<JointTrajectory, TrajectoryError> {
        self.check_state("start state", start, true)?;
        let (dofs, input) = (&self.limits.dofs, &mut self.input);
        pick_into(&mut input.current_position, dofs, &start.q);
        pick_into(&mut input.current_velocity, dofs, &start.qd);
        pick_into(&mut input.current_acceleration, dofs, &start.qdd);
        pick_into(&mut input.target_position, dofs, &start.q);
        input.target_velocity.clear();
        input.target_velocity.resize(dofs.len(), 0.0);
        input.target_acceleration.clear();
        input.target_acceleration.resize(dofs.len(), 0.0);
        input.synchronization = Synchronization::None;
        input.control_interface = ControlInterface::Velocity;
        let r = self.ruckig.calculate(&mut self.input, &mut self.traj);
        self.input.control_interface = ControlInterface::Position;
        self.finish(r, &self.limits.dofs, &start.q)
    }

    /// A motion from `start` through `waypoints` (configurations), ending at rest at the last.
    ///
    /// Via velocities: a joint that keeps its direction of motion across a waypoint passes it
    /// at `via_fraction` of the velocity it could reach there — the smaller of its velocity
    /// limit and `sqrt(a_max · d)` with `d` the shorter neighbouring segment of that joint —
    /// and a joint that reverses stops there. Every segment is a ruckig motion between those
    /// states; a segment that leaves the position limits is retried with half the via
    /// velocities, down to stopping at the waypoint (always feasible). `via_fraction = 0`
    /// stops at every waypoint (straight joint-space segments).
    pub fn through(
        &mut self,
        start: &JointState,
        waypoints: &[Vec<f64>],
        via_fraction: f64,
    ) -> Result<JointTrajectory, TrajectoryError> {
        self.through_states(start, waypoints, via_fraction)
            .map(|(t, _)| t)
    }

    /// [`Self::through`], with the state the motion passes each waypoint in (its via
    /// velocity; acceleration zero; the last at rest): the targets an online tracker chains
    /// to follow the same motion ([`crate::controller::Controller::set_target`]), one segment
    /// per target.
    pub fn through_states(
        &mut self,
        start: &JointState,
        waypoints: &[Vec<f64>],
        via_fraction: f64,
    ) -> Result<(JointTrajectory, Vec<JointState>), TrajectoryError> {
        self.check_state("start state", start, true)?;
        for w in waypoints {
            self.check_state("waypoint", &JointState::at_rest(w), false)?;
        }
        let Some(last) = waypoints.last() else {
            return Ok((self.state_to_state(start, start)?, Vec::new()));
        };
        let mut states = Vec::with_capacity(waypoints.len());
        let mut points: Vec<&[f64]> = vec![&start.q];
        points.extend(waypoints.iter().map(|w| w.as_slice()));
        let mut out: Option<JointTrajectory> = None;
        let mut current = start.clone();
        for k in 1..points.len() {
            let is_last = k + 1 == points.len();
            let mut fraction = if is_last {
                0.0
            } else {
                via_fraction.clamp(0.0, 1.0)
            };
            let (seg, target_state) = loop {
                let mut target = JointState::at_rest(points[k]);
                if fraction > 0.0 {
                    for (i, &d) in self.limits.dofs.iter().enumerate() {
                        let before = points[k][d] - points[k - 1][d];
                        let after = points[k + 1][d] - points[k][d];
                        if before * after > 0.0 {
                            let dist = before.abs().min(after.abs());
                            let reach = (self.limits.acceleration[i] * dist).sqrt();
                            target.qd[d] =
                                before.signum() * fraction * reach.min(self.limits.velocity[i]);
                        }
                    }
                }
                match self.state_to_state(&current, &target) {
                    Ok(seg) => break (seg, target),
                    Err(TrajectoryError::PositionLimit { .. }) if fraction > 1e-3 => {
                        fraction /= 2.0;
                    }
                    Err(TrajectoryError::PositionLimit { .. }) if fraction > 0.0 => {
                        fraction = 0.0;
                    }
                    Err(e) => return Err(e),
                }
            };
            // The segment ends exactly at its target state (to ruckig's 1e-12): continue from
            // that state itself, so that a stop at a waypoint is an exact rest and the next
            // rest-to-rest segment is a straight line.
            current = target_state.clone();
            states.push(target_state);
            match &mut out {
                Some(t) => t.append(&seg),
                None => out = Some(seg),
            }
        }
        Ok((
            out.unwrap_or_else(|| empty(self.nq, &self.limits.dofs, last)),
            states,
        ))
    }
}

fn empty(nq: usize, dofs: &[usize], q: &[f64]) -> JointTrajectory {
    JointTrajectory {
        nq,
        dofs: dofs.to_vec(),
        rest: q.to_vec(),
        times: vec![0.0],
        coeffs: Vec::new(),
    }
}

/// States `[q, q̇, q̈]` of the moving joints at `t`.
fn state(traj: &Trajectory, t: f64) -> Vec<[f64; 3]> {
    let (p, v, a) = traj.at_time(t);
    p.iter()
        .zip(&v)
        .zip(&a)
        .map(|((p, v), a)| [*p, *v, *a])
        .collect()
}

/// Whether one constant jerk per joint explains the interval; the jerks when it does.
fn one_piece(s0: &[[f64; 3]], s1: &[[f64; 3]], dt: f64, jerks: &mut Vec<f64>) -> bool {
    jerks.clear();
    for (a, b) in s0.iter().zip(s1) {
        let j = (b[2] - a[2]) / dt;
        let v = a[1] + dt * (a[2] + dt * j / 2.0);
        let p = a[0] + dt * (a[1] + dt * (a[2] / 2.0 + dt * j / 6.0));
        let tol_v = 1e-12 * (1.0 + b[1].abs());
        let tol_p = 1e-12 * (1.0 + b[0].abs());
        if (v - b[1]).abs() > tol_v || (p - b[0]).abs() > tol_p {
            return false;
        }
        jerks.push(j);
    }
    true
}

/// `dst` becomes `v` at the configuration indices `dofs` (in place: no allocation once `dst`
/// has held as many).
fn pick_into(dst: &mut Vec<f64>, dofs: &[usize], v: &[f64]) {
    dst.clear();
    dst.extend(dofs.iter().map(|&d| v[d]));
}

/// Recovers the constant-jerk pieces of a ruckig trajectory (see the module docs).
fn reconstruct(traj: &Trajectory, nq: usize, dofs: &[usize], rest: &[f64]) -> JointTrajectory {
    const GRID: f64 = 0.02;
    const MIN_WIDTH: f64 = 1e-7;
    let duration = traj.get_duration();
    let n = dofs.len();
    let mut out = JointTrajectory {
        nq,
        dofs: dofs.to_vec(),
        rest: rest.to_vec(),
        times: Vec::new(),
        coeffs: Vec::new(),
    };
    if duration.is_nan() || duration <= 0.0 {
        out.times.push(0.0);
        return out;
    }
    let steps = (duration / GRID).ceil().max(1.0) as usize;
    let mut jerks = Vec::with_capacity(n);
    let push = |out: &mut JointTrajectory, t0: f64, s0: &[[f64; 3]], jerks: &[f64]| {
        // Merge with the previous piece when every jerk agrees.
        if let Some(&last_t) = out.times.last() {
            let k = out.times.len() - 1;
            let same = (0..n).all(|i| {
                let jp = out.coeffs[k * n + i][3];
                (jp - jerks[i]).abs() <= 1e-6 * (1.0 + jp.abs())
            });
            if same && last_t < t0 {
                return;
            }
        }
        out.times.push(t0);
        for i in 0..n {
            out.coeffs.push([s0[i][0], s0[i][1], s0[i][2], jerks[i]]);
        }
    };
    // Explicit stack of intervals to split, processed left to right.
    let mut t_prev = 0.0;
    let mut s_prev = state(traj, 0.0);
    for k in 1..=steps {
        let t_next = if k == steps {
            duration
        } else {
            k as f64 * GRID
        };
        let s_next = state(traj, t_next);
        let mut stack = vec![(t_next, s_next.clone())];
        while let Some((t1, s1)) = stack.last().cloned() {
            let dt = t1 - t_prev;
            if one_piece(&s_prev, &s1, dt, &mut jerks) || dt <= MIN_WIDTH {
                if dt <= MIN_WIDTH {
                    jerks.clear();
                    jerks.extend(s_prev.iter().zip(&s1).map(|(a, b)| (b[2] - a[2]) / dt));
                }
                push(&mut out, t_prev, &s_prev, &jerks);
                t_prev = t1;
                s_prev = s1;
                stack.pop();
            } else {
                let tm = 0.5 * (t_prev + t1);
                stack.push((tm, state(traj, tm)));
            }
        }
    }
    out.times.push(duration);
    out
}

#[cfg(test)]
mod ruckig_codes {
    use super::*;

    /// Every error result of ruckig maps to a code with ruckig's own number; the two success
    /// results to none.
    #[test]
    fn codes_are_ruckigs() {
        use RuckigResult as R;
        assert_eq!(RuckigCode::of(&R::Working), None);
        assert_eq!(RuckigCode::of(&R::Finished), None);
        for r in [
            R::Error,
            R::ErrorInvalidInput,
            R::ErrorTrajectoryDuration,
            R::ErrorPositionalLimits,
            R::ErrorZeroLimits,
            R::ErrorExecutionTimeCalculation,
            R::ErrorSynchronizationCalculation,
        ] {
            let n = r as i32;
            let code = RuckigCode::of(&RuckigResult::from(n)).expect("an error");
            assert_eq!(code.code(), n, "{code:?}");
            let e = TrajectoryError::Ruckig {
                stage: Some("braking"),
                code,
            }
            .to_string();
            assert!(
                e.contains("while braking") && e.contains(&n.to_string()),
                "{e}"
            );
        }
    }
}
