//! Motion planning to a goal configuration or pose: direct jerk-limited motions when they are
//! collision-free, RRT-Connect with shortcutting around obstacles, Cartesian approach and
//! retreat along the tool axis, every result validated before it is returned.
//!
//! # Validity
//!
//! A returned [`Plan`] starts exactly at the start state, ends at rest at the goal, is within
//! every position, velocity, acceleration and jerk limit (checked analytically per
//! constant-jerk piece), and is collision-free at the checker's resolution guarantee
//! ([`CollisionChecker::first_collision_on_motion`]): rest-to-rest segments follow straight
//! joint-space lines, each checked as a segment; a motion from a moving start follows a
//! curve, checked at time steps short enough that no point of the robot moves more than the
//! resolution between two checks (the step is `resolution / Σ_i ρ_i v_i`, the displacement
//! bound at the trajectory's largest joint speeds).

use std::time::{Duration, Instant};

use astra_robots::{KinematicsData, LinkId, RobotModel, frame_pose};
use nalgebra::{IsometryMatrix3, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::collision::{CollisionChecker, CollisionData, CollisionError};
use crate::diffik::{DiffIk, FrameTask, StepLimits, StepStatus};
use crate::ik::{IkError, IkOptions, PoseIk};
use crate::scene::Scene;
use crate::trajectory::{
    JointState, JointTrajectory, KinematicLimits, LimitViolation, TrajectoryError,
    TrajectoryGenerator, TrajectoryPoint,
};

/// Options of the planner.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanOptions {
    /// Scale on velocity, acceleration and jerk limits, in `(0, 1]`.
    pub limit_scale: f64,
    /// Collision-check resolution (m): the most any point of the robot moves between checks.
    pub resolution: f64,
    /// Pose IK options for [`Planner::plan_to_pose`].
    pub ik: IkOptions,
    /// Budget for the sampling-based search: tree nodes, both trees together (checked before
    /// each extension; a greedy connection may pass it by its own steps). A count, not a
    /// time, so that the same seed plans the same path however busy the machine is.
    pub max_nodes: usize,
    /// An optional wall-clock deadline for the search on top of [`Self::max_nodes`]
    /// ([`PlanError::Deadline`]); `None` (the default) keeps planning deterministic.
    pub deadline: Option<Duration>,
    /// RRT-Connect extension step (rad, the largest joint change per step).
    pub rrt_step: f64,
    /// Shortcutting attempts on a sampled path.
    pub shortcut_attempts: usize,
    /// Seed of the sampling.
    pub random_seed: u64,
    /// Fraction of the feasible via velocity to keep at the waypoints of a sampled path
    /// (0 stops at every waypoint: straight segments). A path that keeps moving is checked
    /// densely and replaced by the stopping one when it collides.
    pub via_fraction: f64,
}

impl Default for PlanOptions {
    fn default() -> Self {
        Self {
            limit_scale: 1.0,
            resolution: 0.005,
            ik: IkOptions::default(),
            max_nodes: 10_000,
            deadline: None,
            rrt_step: 0.3,
            shortcut_attempts: 100,
            random_seed: 0xA57A,
            via_fraction: 0.6,
        }
    }
}

/// How a plan was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanKind {
    /// The direct motion to the goal.
    Direct,
    /// RRT-Connect, shortcut.
    Sampled {
        /// Nodes in both trees when they connected.
        nodes: usize,
    },
    /// A straight tool-axis line (approach or retreat).
    Cartesian,
}

/// A validated motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The timed motion.
    pub trajectory: JointTrajectory,
    /// Its geometric waypoints, start and goal included.
    pub path: Vec<Vec<f64>>,
    /// The states the motion passes through, in order, the goal (at rest) last: each
    /// waypoint with its via velocity (and a stop's end, for a plan from a moving start that
    /// brakes first). An online tracker that chains them as targets
    /// ([`crate::controller::Controller::set_target`]) follows the same motion from the
    /// measured state.
    pub targets: Vec<JointState>,
    /// How it was found.
    pub kind: PlanKind,
    /// Time spent planning.
    pub planning_time: Duration,
}

/// Why no plan was returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The goal pose has no acceptable IK solution.
    #[error("the goal pose has no acceptable IK solution: {0}")]
    Ik(#[from] IkError),
    /// The start collides.
    #[error("the start configuration is in collision (`{a}` against `{b}`)")]
    StartInCollision {
        /// One body.
        a: String,
        /// The other.
        b: String,
    },
    /// The goal collides.
    #[error("the goal configuration is in collision (`{a}` against `{b}`)")]
    GoalInCollision {
        /// One body.
        a: String,
        /// The other.
        b: String,
    },
    /// The start or goal is invalid (dimension, limits, NaN) or a motion is infeasible.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// The collision checker rejected an input.
    #[error(transparent)]
    Collision(#[from] CollisionError),
    /// The start moves, and even the fastest stop from it collides.
    #[error(
        "even the fastest stop from the moving start collides at t = {t:.3} s (`{a}` against `{b}`)"
    )]
    StopCollides {
        /// When.
        t: f64,
        /// One body.
        a: String,
        /// The other.
        b: String,
    },
    /// The search found no collision-free path within its node budget
    /// ([`PlanOptions::max_nodes`]).
    #[error("no collision-free path found within {nodes} tree nodes")]
    NoPath {
        /// Nodes explored.
        nodes: usize,
    },
    /// The opt-in wall-clock deadline ([`PlanOptions::deadline`]) came before a path.
    #[error("no collision-free path found before the {deadline_ms:.0} ms deadline ({nodes} nodes)")]
    Deadline {
        /// Nodes explored.
        nodes: usize,
        /// The deadline (ms).
        deadline_ms: f64,
    },
    /// The Cartesian line cannot be followed (a joint limit, a singularity or a collision).
    #[error("the straight tool line cannot be followed: {0}")]
    CartesianBlocked(String),
    /// A built motion failed its final check (a bug: reported rather than returned).
    #[error("internal check failed: {0}")]
    Invalid(String),
}

/// A trajectory's problems: limit violations and the first collision.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryReport {
    /// Every exceeded limit.
    pub limit_violations: Vec<LimitViolation>,
    /// Every collision found at the check resolution.
    pub collisions: Vec<TrajectoryCollision>,
}

/// A collision along a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryCollision {
    /// When (s from the trajectory's start).
    pub t: f64,
    /// The first body (a link or an attached object).
    pub a: String,
    /// The second body.
    pub b: String,
}

/// Planner over one robot and one scene; holds the checker, IK and generator.
pub struct Planner {
    model: RobotModel,
    checker: CollisionChecker,
    data: CollisionData,
    generator: TrajectoryGenerator,
    ik: PoseIk,
    options: PlanOptions,
    tcp: LinkId,
    kin: KinematicsData,
    point: TrajectoryPoint,
}

impl std::fmt::Debug for Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner")
            .field("options", &self.options)
            .finish()
    }
}

fn distance_inf(a: &[f64], b: &[f64], dofs: &[usize]) -> f64 {
    dofs.iter()
        .map(|&d| (a[d] - b[d]).abs())
        .fold(0.0, f64::max)
}

impl Planner {
    /// A planner for `model` in `scene`, placing the model's TCP.
    ///
    /// ```
    /// use astra_control::planner::{PlanOptions, Planner};
    /// use astra_control::trajectory::JointState;
    /// use astra_control::Scene;
    /// let panda = astra_robots::panda();
    /// let scene = Scene::from_toml_str(r#"
    ///     [[obstacle]]
    ///     name = "table"
    ///     shape = "box"
    ///     size = [1.0, 1.0, 0.04]
    ///     position = [0.5, 0.0, -0.02]
    /// "#, "<example>", None)?;
    /// let mut planner = Planner::new(&panda, &scene, PlanOptions::default())?;
    /// let start = JointState::at_rest(panda.configuration("ready").unwrap());
    /// let mut goal = start.q.clone();
    /// goal[0] = 0.8;
    /// let plan = planner.plan_to_config(&start, &goal)?;
    /// assert!(plan.trajectory.duration() > 0.0);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(model: &RobotModel, scene: &Scene, options: PlanOptions) -> Result<Self, PlanError> {
        let tcp = model
            .tcp()
            .ok_or_else(|| PlanError::Ik(IkError::UnknownFrame("(the model has no TCP)".into())))?;
        let frame = model.link(tcp).name.clone();
        let checker = CollisionChecker::new(model, scene);
        let data = checker.data();
        Ok(Self {
            model: model.clone(),
            data,
            checker,
            generator: TrajectoryGenerator::new(model, options.limit_scale)?,
            ik: PoseIk::new(model, &frame)?,
            options,
            tcp,
            kin: KinematicsData::new(model),
            point: TrajectoryPoint::new(model.nq()),
        })
    }

    /// Plans in `scene` at `limit_scale` of the limits from now on, with nothing attached: the
    /// planner is then the one [`Planner::new`] builds with them (the scene as it is at each
    /// decision of an episode, one planner for all of them). A scale outside `(0, 1]` is an
    /// error and changes nothing.
    pub fn reset(&mut self, scene: &Scene, limit_scale: f64) -> Result<(), PlanError> {
        if limit_scale != self.options.limit_scale {
            self.generator = TrajectoryGenerator::new(&self.model, limit_scale)?;
            self.options.limit_scale = limit_scale;
        }
        self.checker.set_scene(scene);
        self.data = self.checker.data();
        Ok(())
    }

    /// The collision checker (e.g. to attach a grasped object).
    pub fn checker_mut(&mut self) -> &mut CollisionChecker {
        &mut self.checker
    }

    /// The collision checker.
    pub fn checker(&self) -> &CollisionChecker {
        &self.checker
    }

    /// The limits plans respect.
    pub fn limits(&self) -> &KinematicLimits {
        self.generator.limits()
    }

    /// The options.
    pub fn options(&self) -> &PlanOptions {
        &self.options
    }

    fn dofs(&self) -> &[usize] {
        &self.generator.limits().dofs
    }

    fn collision_names(&mut self, q: &[f64]) -> Result<Option<(String, String)>, PlanError> {
        Ok(self
            .checker
            .first_collision(&mut self.data, q)?
            .map(|(a, b)| {
                (
                    self.checker.body_name(a).to_string(),
                    self.checker.body_name(b).to_string(),
                )
            }))
    }

    fn segment_free(&mut self, a: &[f64], b: &[f64]) -> Result<bool, PlanError> {
        Ok(self
            .checker
            .motion_is_valid(&mut self.data, a, b, self.options.resolution)?)
    }

    /// A plan from `start` (any state within the limits) to the configuration `goal`, ending
    /// at rest.
    pub fn plan_to_config(&mut self, start: &JointState, goal: &[f64]) -> Result<Plan, PlanError> {
        let t0 = Instant::now();
        let mut goal_q = start.q.clone();
        if goal.len() != start.q.len() {
            return Err(TrajectoryError::Dimension {
                what: "goal",
                expected: start.q.len(),
                got: goal.len(),
            }
            .into());
        }
        for &d in self.dofs() {
            goal_q[d] = goal[d];
        }
        // Validates lengths, finiteness and limits first.
        let direct = self
            .generator
            .state_to_state(start, &JointState::at_rest(&goal_q));
        if let Err(
            e @ (TrajectoryError::NonFinite { .. }
            | TrajectoryError::Dimension { .. }
            | TrajectoryError::StateOutsideLimits { .. }),
        ) = &direct
        {
            return Err(e.clone().into());
        }
        if let Some((a, b)) = self.collision_names(&start.q)? {
            return Err(PlanError::StartInCollision { a, b });
        }
        if let Some((a, b)) = self.collision_names(&goal_q)? {
            return Err(PlanError::GoalInCollision { a, b });
        }
        let moving = self
            .dofs()
            .iter()
            .any(|&d| start.qd[d] != 0.0 || start.qdd[d] != 0.0);
        // A moving start: the direct curve when it is free, else stop first and plan from rest.
        let (prefix, from) = if moving {
            match direct {
                Ok(traj) if self.first_collision_on(&traj)?.is_none() => {
                    let targets = vec![JointState::at_rest(&goal_q)];
                    let path = vec![start.q.clone(), goal_q];
                    return self.finish(traj, path, targets, PlanKind::Direct, t0);
                }
                Ok(_) | Err(TrajectoryError::PositionLimit { .. }) => {
                    let stop = self.generator.brake(start)?;
                    if let Some(TrajectoryCollision { t, a, b }) = self.first_collision_on(&stop)? {
                        return Err(PlanError::StopCollides { t, a, b });
                    }
                    let end = stop.end_state().q;
                    (Some(stop), end)
                }
                Err(e) => return Err(e.into()),
            }
        } else {
            let direct = direct?;
            if self.segment_free(&start.q, &goal_q)? {
                let targets = vec![JointState::at_rest(&goal_q)];
                let path = vec![start.q.clone(), goal_q];
                return self.finish(direct, path, targets, PlanKind::Direct, t0);
            }
            (None, start.q.clone())
        };
        if let Some((a, b)) = self.collision_names(&from)? {
            return Err(PlanError::StartInCollision { a, b });
        }
        let (path, nodes) = if self.segment_free(&from, &goal_q)? {
            (vec![from.clone(), goal_q.clone()], 0)
        } else {
            let (raw, nodes) = self.rrt_connect(&from, &goal_q, t0)?;
            (self.shortcut(raw)?, nodes)
        };
        let rest = JointState::at_rest(&from);
        let mut traj = None;
        if self.options.via_fraction > 0.0 && path.len() > 2 {
            let t = self
                .generator
                .through_states(&rest, &path[1..], self.options.via_fraction)?;
            if self.first_collision_on(&t.0)?.is_none() {
                traj = Some(t);
            }
        }
        let (body, body_targets) = match traj {
            Some(t) => t,
            None => self.generator.through_states(&rest, &path[1..], 0.0)?,
        };
        let mut full_path = Vec::new();
        let mut targets = Vec::new();
        let trajectory = match prefix {
            Some(mut stop) => {
                full_path.push(start.q.clone());
                targets.push(stop.end_state());
                stop.append(&body);
                stop
            }
            None => body,
        };
        full_path.extend(path);
        targets.extend(body_targets);
        self.finish(
            trajectory,
            full_path,
            targets,
            PlanKind::Sampled { nodes },
            t0,
        )
    }

    /// A plan from `start` to a collision-free IK solution for `goal` (`X_WT` of the TCP).
    pub fn plan_to_pose(
        &mut self,
        start: &JointState,
        goal: &IsometryMatrix3<f64>,
    ) -> Result<Plan, PlanError> {
        let seed = start.q.clone();
        let checker = &self.checker;
        let mut data = checker.data();
        let sol = self
            .ik
            .solve(goal, &seed, &self.options.ik, Some((checker, &mut data)))?;
        self.plan_to_config(start, &sol.q)
    }

    /// A straight line of the TCP from its pose at `start` (at rest) by `distance` metres along
    /// its own z axis (negative: backwards; an approach is `+0.1`, a retreat `-0.1`), followed
    /// with the differential-IK QP in 2 mm steps, each joint step then time-parameterised and
    /// collision-checked as a straight segment.
    pub fn cartesian(&mut self, start: &[f64], distance: f64) -> Result<Plan, PlanError> {
        let t0 = Instant::now();
        if !distance.is_finite() {
            return Err(PlanError::CartesianBlocked("distance is not finite".into()));
        }
        // Validates the start (length, finite values, limits).
        self.generator
            .state_to_state(&JointState::at_rest(start), &JointState::at_rest(start))?;
        if let Some((a, b)) = self.collision_names(start)? {
            return Err(PlanError::StartInCollision { a, b });
        }
        let x0 = frame_pose(&self.model, &mut self.kin, start, self.tcp)
            .map_err(|e| PlanError::CartesianBlocked(e.to_string()))?;
        let mut diff = DiffIk::new(&self.model, self.dofs(), 0);
        let step = 0.002;
        let n_steps = (distance.abs() / step).ceil().max(1.0) as usize;
        let mut q = start.to_vec();
        let mut path = vec![q.clone()];
        let mut dq = vec![0.0; q.len()];
        let limits = StepLimits {
            position_gain: Some(1.0),
            velocity_scale: None,
            acceleration: None,
            collision: None,
        };
        for k in 1..=n_steps {
            let s = distance * k as f64 / n_steps as f64;
            let target = x0
                * IsometryMatrix3::from_parts(
                    Translation3::from(Vector3::new(0.0, 0.0, s)),
                    nalgebra::Rotation3::identity(),
                );
            let task = FrameTask {
                frame: self.tcp,
                target,
                weights: [1.0; 6],
                gain: 1.0,
            };
            // A few QP iterations per waypoint converge onto the line.
            for _ in 0..4 {
                let status = diff.step(
                    &q,
                    1.0,
                    std::slice::from_ref(&task),
                    None,
                    1e-6,
                    &limits,
                    None,
                    &mut dq,
                )?;
                if let StepStatus::Fallback(r) = status {
                    return Err(PlanError::CartesianBlocked(format!("QP fell back: {r:?}")));
                }
                for (qi, d) in q.iter_mut().zip(&dq) {
                    *qi += d;
                }
            }
            let x = frame_pose(&self.model, &mut self.kin, &q, self.tcp)
                .map_err(|e| PlanError::CartesianBlocked(e.to_string()))?;
            let off = (x.translation.vector - target.translation.vector).norm();
            if off > 1e-3 {
                return Err(PlanError::CartesianBlocked(format!(
                    "{:.1} mm off the line after {:.1} cm (joint limit or singularity)",
                    off * 1e3,
                    s.abs() * 100.0
                )));
            }
            let prev = path.last().cloned().unwrap_or_default();
            if !self.segment_free(&prev, &q)? {
                let (a, b) = self
                    .collision_names(&q)?
                    .unwrap_or_else(|| ("(between steps)".into(), String::new()));
                return Err(PlanError::CartesianBlocked(format!(
                    "collision after {:.1} cm (`{a}` against `{b}`)",
                    s.abs() * 100.0
                )));
            }
            path.push(q.clone());
        }
        // Keep moving through the 2 mm waypoints, as fast as keeps the TCP within 1 mm of the
        // segment (checked every millisecond) and the motion collision-free; stopping at every
        // waypoint follows the joint-space chords. The plan reports waypoints every 1 cm.
        let thinned: Vec<Vec<f64>> = path
            .iter()
            .enumerate()
            .filter(|(i, _)| i % 5 == 0 || *i == path.len() - 1)
            .map(|(_, p)| p.clone())
            .collect();
        let rest = JointState::at_rest(start);
        let axis = x0.rotation.matrix().column(2).into_owned();
        for fraction in [0.9, 0.45, 0.2] {
            let (traj, targets) = self.generator.through_states(&rest, &path[1..], fraction)?;
            let mut worst: f64 = 0.0;
            for p in traj.samples(0.001) {
                let x = frame_pose(&self.model, &mut self.kin, &p.q, self.tcp)
                    .map_err(|e| PlanError::CartesianBlocked(e.to_string()))?;
                // Distance from the segment (not just the line).
                let rel = x.translation.vector - x0.translation.vector;
                let along = rel.dot(&axis).clamp(distance.min(0.0), distance.max(0.0));
                worst = worst.max((rel - axis * along).norm());
            }
            if worst <= 1e-3 && self.first_collision_on(&traj)?.is_none() {
                return self.finish(traj, thinned, targets, PlanKind::Cartesian, t0);
            }
        }
        let (traj, targets) = self.generator.through_states(&rest, &path[1..], 0.0)?;
        self.finish(traj, thinned, targets, PlanKind::Cartesian, t0)
    }

    /// The first collision along a trajectory at the resolution guarantee: time and bodies.
    fn first_collision_on(
        &mut self,
        traj: &JointTrajectory,
    ) -> Result<Option<TrajectoryCollision>, PlanError> {
        let dofs = traj.dofs().to_vec();
        // Largest speed per joint over the trajectory (sampled at the pieces' scale, padded by
        // the velocity limit when larger: the bound must hold between samples).
        let limits = self.generator.limits();
        let zeros = vec![0.0; traj.nq()];
        let mut speeds = vec![0.0; traj.nq()];
        for (i, &d) in dofs.iter().enumerate() {
            speeds[d] = limits.velocity.get(i).copied().unwrap_or(0.0);
        }
        let per_second = self.checker.displacement_bound(&zeros, &speeds);
        let duration = traj.duration();
        if per_second <= 0.0 || duration <= 0.0 {
            return Ok(None);
        }
        let dt = self.options.resolution / per_second;
        let steps = (duration / dt).ceil() as usize;
        for k in 0..=steps {
            let t = (k as f64 * dt).min(duration);
            traj.sample_into(t, &mut self.point);
            if let Some((a, b)) = self
                .checker
                .first_collision(&mut self.data, &self.point.q)?
            {
                return Ok(Some(TrajectoryCollision {
                    t,
                    a: self.checker.body_name(a).to_string(),
                    b: self.checker.body_name(b).to_string(),
                }));
            }
        }
        Ok(None)
    }

    /// Checks a trajectory: every limit analytically, collisions densely (as for plans).
    pub fn check(&mut self, traj: &JointTrajectory) -> Result<TrajectoryReport, PlanError> {
        let limit_violations = traj.limit_violations(self.generator.limits(), 1e-9);
        let mut collisions = Vec::new();
        if let Some(c) = self.first_collision_on(traj)? {
            collisions.push(c);
        }
        Ok(TrajectoryReport {
            limit_violations,
            collisions,
        })
    }

    fn finish(
        &mut self,
        trajectory: JointTrajectory,
        path: Vec<Vec<f64>>,
        targets: Vec<JointState>,
        kind: PlanKind,
        t0: Instant,
    ) -> Result<Plan, PlanError> {
        let v = trajectory.limit_violations(self.generator.limits(), 1e-9);
        if let Some(v) = v.first() {
            return Err(PlanError::Invalid(format!(
                "{} limit of joint {} exceeded at t = {:.4} s ({} vs {})",
                v.kind.as_str(),
                v.joint,
                v.t,
                v.value,
                v.limit
            )));
        }
        // Collisions were checked where the motion was built: straight segments as segments,
        // curves densely.
        Ok(Plan {
            trajectory,
            path,
            targets,
            kind,
            planning_time: t0.elapsed(),
        })
    }

    /// RRT-Connect between two collision-free configurations (limited joints only).
    fn rrt_connect(
        &mut self,
        start: &[f64],
        goal: &[f64],
        t0: Instant,
    ) -> Result<(Vec<Vec<f64>>, usize), PlanError> {
        // Owned: the search borrows the planner mutably (its checker); once per query.
        let dofs = self.dofs().to_vec();
        let limits = self.generator.limits().clone();
        let mut rng = ChaCha8Rng::seed_from_u64(self.options.random_seed);
        // Trees: nodes and parents.
        let mut trees: [(Vec<Vec<f64>>, Vec<usize>); 2] = [
            (vec![start.to_vec()], vec![usize::MAX]),
            (vec![goal.to_vec()], vec![usize::MAX]),
        ];
        let step = self.options.rrt_step;
        let mut sample = start.to_vec();
        let mut a = 0;
        loop {
            let nodes = trees[0].0.len() + trees[1].0.len();
            if nodes >= self.options.max_nodes {
                return Err(PlanError::NoPath { nodes });
            }
            if let Some(deadline) = self.options.deadline
                && t0.elapsed() > deadline
            {
                return Err(PlanError::Deadline {
                    nodes,
                    deadline_ms: deadline.as_secs_f64() * 1e3,
                });
            }
            for (i, &d) in dofs.iter().enumerate() {
                sample[d] = rng.random_range(limits.lower[i]..=limits.upper[i]);
            }
            // Extend tree a towards the sample by one step.
            let Some(new_a) = self.extend(&mut trees[a], &sample, step, &dofs)? else {
                a = 1 - a;
                continue;
            };
            let target = trees[a].0[new_a].clone();
            // Connect tree b towards the new node greedily.
            let b = 1 - a;
            let mut reached = None;
            loop {
                match self.extend(&mut trees[b], &target, step, &dofs)? {
                    None => break,
                    Some(k) => {
                        if distance_inf(&trees[b].0[k], &target, &dofs) < 1e-12 {
                            reached = Some(k);
                            break;
                        }
                    }
                }
            }
            if let Some(kb) = reached {
                let trace = |tree: &(Vec<Vec<f64>>, Vec<usize>), mut k: usize| {
                    let mut out = Vec::new();
                    while k != usize::MAX {
                        out.push(tree.0[k].clone());
                        k = tree.1[k];
                    }
                    out
                };
                let mut from_a = trace(&trees[a], new_a);
                let from_b = trace(&trees[b], kb);
                from_a.reverse();
                // from_a: root_a .. new_a; from_b: kb (= new_a) .. root_b.
                let mut path = from_a;
                path.extend(from_b.into_iter().skip(1));
                if a == 1 {
                    path.reverse();
                }
                let nodes = trees[0].0.len() + trees[1].0.len();
                return Ok((path, nodes));
            }
            a = 1 - a;
        }
    }

    /// Adds one node at most `step` (∞-norm) from the tree's nearest node towards `target`
    /// (the target itself when closer) when that motion is free.
    fn extend(
        &mut self,
        tree: &mut (Vec<Vec<f64>>, Vec<usize>),
        target: &[f64],
        step: f64,
        dofs: &[usize],
    ) -> Result<Option<usize>, PlanError> {
        let (nearest, dist) = tree
            .0
            .iter()
            .enumerate()
            .map(|(i, n)| (i, distance_inf(n, target, dofs)))
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap_or((0, 0.0));
        if dist < 1e-12 {
            return Ok(None);
        }
        let from = tree.0[nearest].clone();
        let mut next = from.clone();
        let s = (step / dist).min(1.0);
        for &d in dofs {
            next[d] = from[d] + s * (target[d] - from[d]);
        }
        if !self.segment_free(&from, &next)? {
            return Ok(None);
        }
        tree.0.push(next);
        tree.1.push(nearest);
        Ok(Some(tree.0.len() - 1))
    }

    /// Shortcutting: first greedily from the start (each waypoint joined to the farthest
    /// later one it sees directly, trying the farthest first), then random shortcuts between
    /// the remaining waypoints, `shortcut_attempts` at most and never more than four per
    /// waypoint left.
    fn shortcut(&mut self, path: Vec<Vec<f64>>) -> Result<Vec<Vec<f64>>, PlanError> {
        let mut greedy = vec![path[0].clone()];
        let mut i = 0;
        while i + 1 < path.len() {
            let mut next = i + 1;
            for j in (i + 2..path.len()).rev() {
                if self.segment_free(&path[i], &path[j])? {
                    next = j;
                    break;
                }
            }
            greedy.push(path[next].clone());
            i = next;
        }
        let mut path = greedy;
        let mut rng = ChaCha8Rng::seed_from_u64(self.options.random_seed ^ 0x5107);
        let attempts = self.options.shortcut_attempts.min(4 * path.len());
        for _ in 0..attempts {
            if path.len() <= 2 {
                break;
            }
            let i = rng.random_range(0..path.len() - 2);
            let j = rng.random_range(i + 2..path.len());
            if self.segment_free(&path[i], &path[j])? {
                path.drain(i + 1..j);
            }
        }
        Ok(path)
    }
}

/// [`Planner::plan_to_config`] with a one-off planner.
pub fn plan_to_config(
    model: &RobotModel,
    scene: &Scene,
    start: &JointState,
    goal: &[f64],
    options: PlanOptions,
) -> Result<Plan, PlanError> {
    Planner::new(model, scene, options)?.plan_to_config(start, goal)
}

/// [`Planner::plan_to_pose`] with a one-off planner.
pub fn plan_to_pose(
    model: &RobotModel,
    scene: &Scene,
    start: &JointState,
    goal: &IsometryMatrix3<f64>,
    options: PlanOptions,
) -> Result<Plan, PlanError> {
    Planner::new(model, scene, options)?.plan_to_pose(start, goal)
}
