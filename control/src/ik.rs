//! Pose inverse kinematics: converge a frame onto a target pose from a seed, restarting from
//! other seeds when stuck.
//!
//! # Method
//!
//! Each iteration is one Levenberg–Marquardt step on the 6D pose error `e` expressed in the
//! *target's* axes (so a zero weight frees rotation or translation about one target axis):
//! `(Jᵀ W J + λ I) Δq = Jᵀ W e`, with `λ = eᵀ W e + λ₀` (Sugihara's damping: large far from
//! the target, vanishing near it, so convergence ends quadratically). While `q + Δq` stays
//! inside the joint limits the step is one 7 × 7 Cholesky solve (`dense.rs`); when it would
//! leave them, the same objective is minimised under the limits as a box-constrained QP,
//! solved exactly by an active-set method. An attempt stops on convergence, on stalling
//! (no progress for several iterations: a local minimum, usually at joint limits), or after
//! `max_iterations`; the next attempt starts from a random configuration (deterministic: the
//! random generator is seeded from the options).
//!
//! Position tolerance is in metres, rotation tolerance in radians (the angle of the residual
//! rotation), both over the axes with non-zero weight.

use std::time::{Duration, Instant};

use astra_robots::{
    JacobianFrame, JointKind, KinematicsData, KinematicsError, LinkId, RobotModel, frame_jacobian,
};
use nalgebra::{IsometryMatrix3, Matrix6xX, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::collision::{CollisionChecker, CollisionData, CollisionError};
use crate::dense::{BoxQpWork, box_qp, cholesky_solve};

/// Options of [`PoseIk::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct IkOptions {
    /// Largest accepted position error (m).
    pub position_tolerance: f64,
    /// Largest accepted rotation error (rad).
    pub rotation_tolerance: f64,
    /// Weights of the error `[x, y, z, rx, ry, rz]` in the target's axes; `0` frees an axis
    /// (e.g. `rz = 0` leaves the rotation about the tool axis free).
    pub weights: [f64; 6],
    /// Iterations per attempt.
    pub max_iterations: usize,
    /// Attempts: the seed, then random configurations.
    pub max_attempts: usize,
    /// An optional wall-clock budget over all attempts ([`IkError::Deadline`]); `None` (the
    /// default) bounds the work by [`Self::max_attempts`] alone, so that the same seed gives
    /// the same solution however busy the machine is.
    pub time_limit: Option<Duration>,
    /// Seed of the random restarts.
    pub random_seed: u64,
    /// Base damping `λ₀` added to `eᵀ W e`.
    pub damping: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            position_tolerance: 1e-5,
            rotation_tolerance: 1e-4,
            weights: [1.0; 6],
            max_iterations: 60,
            max_attempts: 50,
            time_limit: None,
            random_seed: 0x1c,
            damping: 1e-6,
        }
    }
}

/// A converged solution.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// The full configuration (joints outside the chain keep their seed values).
    pub q: Vec<f64>,
    /// Remaining position error (m).
    pub position_error: f64,
    /// Remaining rotation error (rad).
    pub rotation_error: f64,
    /// Iterations over all attempts.
    pub iterations: usize,
    /// Attempts used (1: converged from the seed).
    pub attempts: usize,
}

/// Why no solution was returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The target pose has a NaN or infinite entry.
    #[error("target pose is not finite")]
    NonFiniteTarget,
    /// The seed configuration was rejected.
    #[error("invalid seed configuration")]
    Seed(#[from] KinematicsError),
    /// The frame is not a link of the model.
    #[error("unknown frame `{0}`")]
    UnknownFrame(String),
    /// The target is farther from the chain's first joint than the chain can reach.
    #[error(
        "target is {distance:.3} m from the first joint, beyond the chain's reach of {reach:.3} m"
    )]
    OutOfReach {
        /// Distance of the target from the first movable joint (m).
        distance: f64,
        /// Upper bound of the chain's reach (m).
        reach: f64,
    },
    /// Every attempt ended in a local minimum of the error within the joint limits.
    #[error(
        "unreachable within joint limits: best position error {position_error:.3e} m, rotation error {rotation_error:.3e} rad after {attempts} attempts"
    )]
    Unreachable {
        /// Best position error found (m).
        position_error: f64,
        /// Best rotation error found (rad).
        rotation_error: f64,
        /// Attempts made.
        attempts: usize,
    },
    /// Solutions were found, but every one collides.
    #[error("only colliding solutions: {count} found, e.g. `{a}` against `{b}`")]
    OnlyColliding {
        /// Colliding solutions found.
        count: usize,
        /// One colliding pair of the first.
        a: String,
        /// Its other body.
        b: String,
        /// The first colliding solution.
        q: Vec<f64>,
    },
    /// The attempt budget ran out while attempts were still making progress.
    #[error(
        "did not converge: best position error {position_error:.3e} m, rotation error {rotation_error:.3e} rad after {attempts} attempts"
    )]
    DidNotConverge {
        /// Best position error found (m).
        position_error: f64,
        /// Best rotation error found (rad).
        rotation_error: f64,
        /// Attempts made.
        attempts: usize,
    },
    /// The opt-in wall-clock budget ([`IkOptions::time_limit`]) ran out before a solution
    /// (or a colliding one: then [`IkError::OnlyColliding`]).
    #[error("no solution before the {limit_ms:.1} ms time limit ({attempts} attempts)")]
    Deadline {
        /// Attempts made.
        attempts: usize,
        /// The limit (ms).
        limit_ms: f64,
    },
    /// The collision checker rejected a configuration.
    #[error(transparent)]
    Collision(#[from] CollisionError),
    /// A differential-IK step was asked with invalid parameters.
    #[error("invalid differential-IK step: {0}")]
    InvalidStep(String),
}

/// How one attempt ended.
enum Descent {
    Converged,
    Stalled,
    Exhausted,
}

/// Pose IK for one frame of one model; holds all scratch space, so solves allocate only
/// their result.
#[derive(Debug, Clone)]
pub struct PoseIk {
    model: RobotModel,
    frame: LinkId,
    dofs: Vec<usize>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    /// Where the first movable joint of the chain sits (fixed) and how far the frame can be
    /// from it at most.
    reach_center: Vector3<f64>,
    reach: f64,
    kin: KinematicsData,
    jac: Matrix6xX<f64>,
    // Row-major n × n and n-vectors.
    h: Vec<f64>,
    h_copy: Vec<f64>,
    g: Vec<f64>,
    dq: Vec<f64>,
    step_lo: Vec<f64>,
    step_hi: Vec<f64>,
    jw: Vec<f64>,
    work: BoxQpWork,
}

/// The pose error of `x` against `target`, `[position; rotation]` in the target's axes.
pub fn pose_error(x: &IsometryMatrix3<f64>, target: &IsometryMatrix3<f64>) -> Vector6<f64> {
    let rt_inv = target.rotation.inverse();
    let ep = rt_inv * (target.translation.vector - x.translation.vector);
    let r_err = x.rotation.inverse() * target.rotation;
    let er = UnitQuaternion::from_rotation_matrix(&r_err).scaled_axis();
    Vector6::new(ep.x, ep.y, ep.z, er.x, er.y, er.z)
}

impl PoseIk {
    /// IK for `frame` (a link name, e.g. `panda_hand_tcp`) of `model`, moving the joints of
    /// the chain from the root to it.
    ///
    /// ```
    /// use astra_control::{IkOptions, PoseIk};
    /// use astra_robots::{KinematicsData, frame_pose};
    /// let panda = astra_robots::panda();
    /// let mut ik = PoseIk::new(&panda, "panda_hand_tcp")?;
    /// // A target that is reachable: the TCP pose of another configuration.
    /// let mut q_goal = panda.configuration("ready").unwrap().to_vec();
    /// q_goal[0] = 0.5;
    /// q_goal[3] = -1.9;
    /// let mut kin = KinematicsData::new(&panda);
    /// let target = frame_pose(&panda, &mut kin, &q_goal, panda.tcp().unwrap())?;
    /// let seed = panda.configuration("ready").unwrap();
    /// let sol = ik.solve(&target, seed, &IkOptions::default(), None)?;
    /// assert!(sol.position_error <= 1e-5 && sol.rotation_error <= 1e-4);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(model: &RobotModel, frame: &str) -> Result<Self, IkError> {
        let root = model.link(model.root()).name.clone();
        let chain = model
            .chain(&root, frame)
            .map_err(|_| IkError::UnknownFrame(frame.to_string()))?;
        let dofs = chain.dofs.clone();
        let n = dofs.len();
        let lo: Vec<f64> = dofs.iter().map(|&d| model.dof_limits(d).lower).collect();
        let hi: Vec<f64> = dofs.iter().map(|&d| model.dof_limits(d).upper).collect();
        // Reach: from the first movable joint's origin (fixed whatever q), the sum of the
        // rigid offsets below it plus prismatic travel bounds the frame's distance.
        let mut kin = KinematicsData::new(model);
        let neutral = model.neutral_configuration();
        astra_robots::forward_kinematics(model, &mut kin, &neutral)?;
        let mut reach_center = Vector3::zeros();
        let mut reach = 0.0;
        let mut seen_movable = false;
        for &jid in &chain.joints {
            let j = model.joint(jid);
            if seen_movable {
                reach += j.origin.translation.vector.norm();
            }
            if j.kind.is_movable() {
                if !seen_movable {
                    reach_center = kin.pose(j.child).translation.vector;
                    seen_movable = true;
                }
                if j.kind == JointKind::Prismatic
                    && let Some(l) = j.limits
                {
                    reach += l.lower.abs().max(l.upper.abs());
                }
            }
        }
        Ok(Self {
            model: model.clone(),
            frame: chain.tip,
            dofs,
            lo,
            hi,
            reach_center,
            reach,
            kin,
            jac: Matrix6xX::zeros(model.nq()),
            h: vec![0.0; n * n],
            h_copy: vec![0.0; n * n],
            g: vec![0.0; n],
            dq: vec![0.0; n],
            step_lo: vec![0.0; n],
            step_hi: vec![0.0; n],
            jw: vec![0.0; 6 * n],
            work: BoxQpWork::new(n),
        })
    }

    /// The configuration indices this IK moves.
    pub fn dofs(&self) -> &[usize] {
        &self.dofs
    }

    /// The frame it places.
    pub fn frame(&self) -> LinkId {
        self.frame
    }

    /// Converges the frame onto `target` (`X_WF` in the root frame) from `seed`. With a
    /// collision checker, a converged configuration that collides does not count: the search
    /// restarts, and if only colliding solutions were found the error says so.
    pub fn solve(
        &mut self,
        target: &IsometryMatrix3<f64>,
        seed: &[f64],
        options: &IkOptions,
        mut collision: Option<(&CollisionChecker, &mut CollisionData)>,
    ) -> Result<IkSolution, IkError> {
        let finite = target.translation.vector.iter().all(|v| v.is_finite())
            && target.rotation.matrix().iter().all(|v| v.is_finite());
        if !finite {
            return Err(IkError::NonFiniteTarget);
        }
        // Validates the seed's length and values.
        astra_robots::frame_pose(&self.model, &mut self.kin, seed, self.frame)?;
        let start = Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(options.random_seed);
        let mut q = seed.to_vec();
        // Joints of the chain are clamped into their limits first.
        for (k, &d) in self.dofs.iter().enumerate() {
            q[d] = q[d].clamp(self.lo[k], self.hi[k]);
        }
        let distance = (target.translation.vector - self.reach_center).norm();
        let position_weighted = options.weights[..3].iter().all(|w| *w > 0.0);
        if position_weighted && distance > self.reach + options.position_tolerance {
            return Err(IkError::OutOfReach {
                distance,
                reach: self.reach,
            });
        }
        let mut iterations = 0;
        let mut best = (f64::INFINITY, f64::INFINITY);
        let mut any_exhausted = false;
        let mut colliding: Option<(usize, String, String, Vec<f64>)> = None;
        let mut attempts = 0;
        while attempts < options.max_attempts.max(1) {
            if attempts > 0 {
                if let Some(limit) = options.time_limit
                    && start.elapsed() > limit
                {
                    // Colliding solutions found by then say more than the deadline.
                    if let Some((count, a, b, q)) = colliding {
                        return Err(IkError::OnlyColliding { count, a, b, q });
                    }
                    return Err(IkError::Deadline {
                        attempts,
                        limit_ms: limit.as_secs_f64() * 1e3,
                    });
                }
                for (k, &d) in self.dofs.iter().enumerate() {
                    q[d] = rng.random_range(self.lo[k]..=self.hi[k]);
                }
            }
            attempts += 1;
            let (outcome, its, pe, re) = self.descend(&mut q, target, options)?;
            iterations += its;
            if pe + re < best.0 + best.1 {
                best = (pe, re);
            }
            match outcome {
                Descent::Converged => {
                    if let Some((checker, data)) = collision.as_mut()
                        && let Some((a, b)) = checker.first_collision(data, &q)?
                    {
                        match &mut colliding {
                            Some(c) => c.0 += 1,
                            None => {
                                colliding = Some((
                                    1,
                                    checker.body_name(a).to_string(),
                                    checker.body_name(b).to_string(),
                                    q.clone(),
                                ))
                            }
                        }
                        continue;
                    }
                    return Ok(IkSolution {
                        q,
                        position_error: pe,
                        rotation_error: re,
                        iterations,
                        attempts,
                    });
                }
                Descent::Stalled => {}
                Descent::Exhausted => any_exhausted = true,
            }
        }
        if let Some((count, a, b, q)) = colliding {
            return Err(IkError::OnlyColliding { count, a, b, q });
        }
        let (position_error, rotation_error) = best;
        if any_exhausted {
            Err(IkError::DidNotConverge {
                position_error,
                rotation_error,
                attempts,
            })
        } else {
            Err(IkError::Unreachable {
                position_error,
                rotation_error,
                attempts,
            })
        }
    }

    /// Masked error norms (position, rotation).
    fn error_norms(e: &Vector6<f64>, w: &[f64; 6]) -> (f64, f64) {
        let m = |i: usize| if w[i] > 0.0 { e[i] * e[i] } else { 0.0 };
        ((m(0) + m(1) + m(2)).sqrt(), (m(3) + m(4) + m(5)).sqrt())
    }

    /// One attempt from `q` (updated in place): iterations, then the outcome and errors.
    fn descend(
        &mut self,
        q: &mut [f64],
        target: &IsometryMatrix3<f64>,
        options: &IkOptions,
    ) -> Result<(Descent, usize, f64, f64), IkError> {
        let n = self.dofs.len();
        let w = &options.weights;
        let rt_inv = target.rotation.inverse();
        let mut last = f64::INFINITY;
        let mut no_progress = 0;
        for it in 0..options.max_iterations {
            let x = frame_jacobian(
                &self.model,
                &mut self.kin,
                q,
                self.frame,
                JacobianFrame::WorldAligned,
                &mut self.jac,
            )?;
            let e = pose_error(&x, target);
            let errs = Self::error_norms(&e, w);
            if errs.0 <= options.position_tolerance && errs.1 <= options.rotation_tolerance {
                return Ok((Descent::Converged, it, errs.0, errs.1));
            }
            // Weighted error and Jacobian in the target's axes: rows sqrt(w_i) (R_tᵀ J)_i.
            let mut ew = [0.0; 6];
            let mut energy = 0.0;
            for r in 0..6 {
                ew[r] = w[r].sqrt() * e[r];
                energy += ew[r] * ew[r];
            }
            // Progress: a stall is several iterations without a 1% decrease.
            if energy < 0.99 * last {
                no_progress = 0;
                last = energy;
            } else {
                no_progress += 1;
                if no_progress >= 8 {
                    return Ok((Descent::Stalled, it, errs.0, errs.1));
                }
            }
            for (k, &d) in self.dofs.iter().enumerate() {
                let col = self.jac.column(d);
                let lin = rt_inv * Vector3::new(col[0], col[1], col[2]);
                let ang = rt_inv * Vector3::new(col[3], col[4], col[5]);
                for r in 0..3 {
                    self.jw[r * n + k] = w[r].sqrt() * lin[r];
                    self.jw[(r + 3) * n + k] = w[r + 3].sqrt() * ang[r];
                }
            }
            let lambda = energy + options.damping;
            for a in 0..n {
                self.g[a] = ew
                    .iter()
                    .enumerate()
                    .map(|(r, e)| self.jw[r * n + a] * e)
                    .sum();
                for b in a..n {
                    let mut s = 0.0;
                    for r in 0..6 {
                        s += self.jw[r * n + a] * self.jw[r * n + b];
                    }
                    if a == b {
                        s += lambda;
                    }
                    self.h[a * n + b] = s;
                    self.h[b * n + a] = s;
                }
            }
            self.h_copy.copy_from_slice(&self.h);
            let ok = cholesky_solve(&mut self.h_copy, n, &self.g, &mut self.dq);
            let mut inside = ok;
            for (k, &d) in self.dofs.iter().enumerate() {
                self.step_lo[k] = self.lo[k] - q[d];
                self.step_hi[k] = self.hi[k] - q[d];
                if !(self.dq[k] >= self.step_lo[k] && self.dq[k] <= self.step_hi[k]) {
                    inside = false;
                }
            }
            if !inside {
                box_qp(
                    &self.h,
                    &self.g,
                    &self.step_lo,
                    &self.step_hi,
                    &mut self.work,
                    &mut self.dq,
                );
            }
            for (k, &d) in self.dofs.iter().enumerate() {
                q[d] = (q[d] + self.dq[k]).clamp(self.lo[k], self.hi[k]);
            }
        }
        // One last evaluation after the final step.
        let x = astra_robots::frame_pose(&self.model, &mut self.kin, q, self.frame)?;
        let e = pose_error(&x, target);
        let final_errs = Self::error_norms(&e, w);
        if final_errs.0 <= options.position_tolerance && final_errs.1 <= options.rotation_tolerance
        {
            return Ok((
                Descent::Converged,
                options.max_iterations,
                final_errs.0,
                final_errs.1,
            ));
        }
        Ok((
            Descent::Exhausted,
            options.max_iterations,
            final_errs.0,
            final_errs.1,
        ))
    }
}
