//! Model-predictive tracking at the control rate: every tick re-plans the rest of the motion
//! from the given (measured) state with ruckig's online update, checks the command, and stops
//! safely when a check fails.
//!
//! # Checks on every command
//!
//! Before a command leaves [`Controller::tick`] it must be within the position, velocity and
//! acceleration limits, **viable** (the jerk-limited stop from it, all joints braking
//! together along the direction of motion, ends inside the position limits), collision-free at the commanded
//! configuration, and collision-free where that stop ends: a look-ahead, so that braking
//! starts while the stop is still free (the braking path between is not checked; the motions
//! to track come from the planner, collision-free by construction). A motion that brakes
//! towards a goal near a limit or a contact passes: its own stop ends before the goal. When a
//! check fails the controller switches to a safe stop: that jerk-limited braking (ruckig's
//! velocity interface, phase synchronised) from the measured state, until at rest; it then holds
//! position until a new goal is set. Because every command it emitted was viable, the braking
//! stays within the position limits where it ends (a stop whose acceleration opposes its
//! velocity may pass that end and come back: only the end is checked). ([`stopping_distance`]
//! bounds the distance of one joint's own fastest stop in closed form; the phase-synchronised
//! stop of the others is slower and may go further.)

use astra_robots::RobotModel;
use ruckig::{
    ControlInterface, InputParameter, OutputParameter, Result as RuckigResult, Ruckig,
    Synchronization,
};

use crate::collision::{CollisionChecker, CollisionData, CollisionError};
use crate::scene::Scene;
use crate::trajectory::{JointState, KinematicLimits, TrajectoryError};

/// Options of the [`Controller`].
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerOptions {
    /// Control period (s).
    pub dt: f64,
    /// Scale on velocity, acceleration and jerk limits, in `(0, 1]`.
    pub limit_scale: f64,
    /// Check every command for collisions against the scene and the robot itself.
    pub check_collisions: bool,
}

impl Default for ControllerOptions {
    fn default() -> Self {
        Self {
            dt: 0.001,
            limit_scale: 1.0,
            check_collisions: true,
        }
    }
}

/// Why the controller stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// The command would have collided.
    Collision {
        /// One body.
        a: String,
        /// The other.
        b: String,
    },
    /// The command broke a limit (`position`, `velocity`, `acceleration` or `viability`).
    Limit {
        /// Configuration index.
        joint: usize,
        /// Which check.
        kind: &'static str,
    },
    /// ruckig could not plan from the measured state.
    Ruckig(String),
    /// [`Controller::stop`] was called.
    Requested,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::Collision { a, b } => {
                write!(f, "the command would collide (`{a}` against `{b}`)")
            }
            StopReason::Limit { joint, kind } => write!(f, "joint {joint}'s {kind} limit"),
            StopReason::Ruckig(m) => write!(f, "no online trajectory: {m}"),
            StopReason::Requested => write!(f, "a stop was requested"),
        }
    }
}

/// What the controller is doing.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlStatus {
    /// No goal yet: holding.
    Idle,
    /// Moving towards the goal.
    Tracking,
    /// At the goal, at rest.
    Reached,
    /// Braking after a failed check.
    Stopping(StopReason),
    /// At rest after a stop, holding until a new goal.
    Stopped(StopReason),
}

/// One command (full configuration length).
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// Commanded positions for the next tick.
    pub q: Vec<f64>,
    /// Commanded velocities.
    pub qd: Vec<f64>,
    /// Commanded accelerations.
    pub qdd: Vec<f64>,
    /// The controller's status after this tick.
    pub status: ControlStatus,
}

impl Command {
    /// A command buffer for `nq` joints.
    pub fn new(nq: usize) -> Self {
        Self {
            q: vec![0.0; nq],
            qd: vec![0.0; nq],
            qdd: vec![0.0; nq],
            status: ControlStatus::Idle,
        }
    }
}

/// Errors of the controller (bad inputs; a failed check is a [`ControlStatus`], not an error).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// Limits or scale.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// Collision queries.
    #[error(transparent)]
    Collision(#[from] CollisionError),
    /// A period that is not a positive number.
    #[error("invalid control period {0} s")]
    Period(f64),
    /// A measured state or goal of the wrong length or with NaN.
    #[error("{what}: {reason}")]
    BadInput {
        /// Which input.
        what: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A goal outside the limits or in collision.
    #[error("goal rejected: {0}")]
    Goal(String),
}

/// An upper bound of the distance a joint travels while braking to rest with jerk `j` and
/// acceleration `a_max` from velocity `v` and acceleration `a` (in the direction of `v`).
///
/// Phase 1 ramps the acceleration to `−a_max` (time `t1 = (a + a_max)/j` for `a` along the
/// motion), during which the speed can still grow to at most `v_p = |v| + a⁺²/(2j)`; then the
/// speed falls at up to `a_max` and the final ramp back to zero acceleration takes `a_max/j`.
/// The distance is at most `v_p (t1 + a_max/j) + v_p²/(2 a_max)`.
pub fn stopping_distance(v: f64, a: f64, a_max: f64, j: f64) -> f64 {
    let s = v.signum();
    let speed = v.abs();
    let along = s * a; // acceleration in the direction of motion
    let a_pos = along.max(0.0);
    let v_peak = speed + a_pos * a_pos / (2.0 * j);
    let t1 = (along + a_max).max(0.0) / j;
    v_peak * (t1 + a_max / j) + v_peak * v_peak / (2.0 * a_max)
}

/// A ruckig input for the joints of `limits`, with their limits set.
fn limited_input(
    limits: &KinematicLimits,
    synchronization: Synchronization,
    control_interface: ControlInterface,
) -> InputParameter {
    let mut input = InputParameter::new(limits.dofs.len());
    input.max_velocity = limits.velocity.clone();
    input.max_acceleration = limits.acceleration.clone();
    input.max_jerk = limits.jerk.clone();
    input.synchronization = synchronization;
    input.control_interface = control_interface;
    input
}

/// The stop reason for a collision between checker bodies `a` and `b`.
fn collision(c: &CollisionChecker, a: crate::Body, b: crate::Body) -> StopReason {
    StopReason::Collision {
        a: c.body_name(a).to_string(),
        b: c.body_name(b).to_string(),
    }
}

/// The 1 kHz tracking controller.
pub struct Controller {
    model: RobotModel,
    limits: KinematicLimits,
    dt: f64,
    checker: Option<(CollisionChecker, CollisionData)>,
    track: Ruckig,
    brake: Ruckig,
    input: InputParameter,
    output: OutputParameter,
    brake_input: InputParameter,
    brake_output: OutputParameter,
    /// The fastest stop from each command (offline, for the look-ahead).
    stop_ruckig: Ruckig,
    stop_input: InputParameter,
    stop_traj: ruckig::Trajectory,
    /// The target state: a goal at rest, or a waypoint passed at its via velocity (and
    /// acceleration).
    goal: Option<JointState>,
    status: ControlStatus,
    stop_q: Vec<f64>,
    /// Whether the last command moved (a velocity or acceleration not zero).
    moving: bool,
    /// Whether the collision check covers where the command's safe stop ends
    /// ([`Controller::set_look_ahead`]).
    look_ahead: bool,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("dt", &self.dt)
            .field("goal", &self.goal)
            .field("status", &self.status)
            .finish()
    }
}

impl Controller {
    /// A controller for the joints of `model` that have jerk limits, checking collisions in
    /// `scene` when the options say so.
    ///
    /// ```
    /// use astra_control::controller::{Command, ControlStatus, Controller, ControllerOptions};
    /// use astra_control::trajectory::JointState;
    /// use astra_control::Scene;
    /// let panda = astra_robots::panda();
    /// let mut ctl = Controller::new(&panda, &Scene::default(), ControllerOptions::default())?;
    /// let mut state = JointState::at_rest(panda.configuration("ready").unwrap());
    /// let mut goal = state.q.clone();
    /// goal[0] = 0.3;
    /// ctl.set_goal(&goal)?;
    /// let mut cmd = Command::new(panda.nq());
    /// for _ in 0..3000 {
    ///     ctl.tick(&state, &mut cmd)?;
    ///     // A perfect robot: the measured state is the command.
    ///     state.q.copy_from_slice(&cmd.q);
    ///     state.qd.copy_from_slice(&cmd.qd);
    ///     state.qdd.copy_from_slice(&cmd.qdd);
    /// }
    /// assert_eq!(cmd.status, ControlStatus::Reached);
    /// assert!((state.q[0] - 0.3).abs() < 1e-9);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(
        model: &RobotModel,
        scene: &Scene,
        options: ControllerOptions,
    ) -> Result<Self, ControlError> {
        let checker = options
            .check_collisions
            .then(|| CollisionChecker::new(model, scene));
        Self::build(model, checker, options)
    }

    /// A controller whose collision checks use `checker` (one already set up for this motion:
    /// a planner's, with the object in the hand attached and the bodies a grasp may touch
    /// left out; [`crate::planner::Planner::checker`]); the options' `check_collisions` is
    /// ignored.
    pub fn with_checker(
        model: &RobotModel,
        checker: CollisionChecker,
        options: ControllerOptions,
    ) -> Result<Self, ControlError> {
        Self::build(model, Some(checker), options)
    }

    fn build(
        model: &RobotModel,
        checker: Option<CollisionChecker>,
        options: ControllerOptions,
    ) -> Result<Self, ControlError> {
        if !(options.dt.is_finite() && options.dt > 0.0) {
            return Err(ControlError::Period(options.dt));
        }
        let dofs = KinematicLimits::limited_dofs(model);
        let limits = KinematicLimits::new(model, &dofs, options.limit_scale)?;
        let n = dofs.len();
        // Set per target (`set_target`): phase synchronisation (straight lines) from rest to
        // rest, time synchronisation otherwise, as the planner's trajectories.
        let input = limited_input(&limits, Synchronization::Time, ControlInterface::Position);
        // Braking along the direction of motion (phase synchronised: the path's tangent, not
        // each joint on its own, which swerves off the planned path), time synchronised
        // where the acceleration is not along the velocity. The look-ahead computes the same
        // stop offline.
        let brake_input =
            limited_input(&limits, Synchronization::Phase, ControlInterface::Velocity);
        let stop_input = limited_input(&limits, Synchronization::Phase, ControlInterface::Velocity);
        let checker = checker.map(|c| {
            let d = c.data();
            (c, d)
        });
        Ok(Self {
            model: model.clone(),
            limits,
            dt: options.dt,
            checker,
            track: Ruckig::new_direct(n, options.dt),
            brake: Ruckig::new_direct(n, options.dt),
            input,
            output: OutputParameter::new_direct(n),
            brake_input,
            brake_output: OutputParameter::new_direct(n),
            stop_ruckig: Ruckig::new_direct_and_offline(n),
            stop_input,
            stop_traj: ruckig::Trajectory::new_direct(n),
            goal: None,
            status: ControlStatus::Idle,
            stop_q: vec![0.0; model.nq()],
            moving: false,
            look_ahead: true,
        })
    }

    /// The limits commands respect.
    pub fn limits(&self) -> &KinematicLimits {
        &self.limits
    }

    /// The control period (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Whether the collision check of each command also covers where its safe stop ends (on
    /// by default). Off, only the commanded configuration itself is checked: for a tick
    /// re-planned from a measured state that contact pushed off its command, whose stop
    /// (from the pushed velocity) predicts where the push, not the plan, would take the arm.
    pub fn set_look_ahead(&mut self, on: bool) {
        self.look_ahead = on;
    }

    /// The current status.
    pub fn status(&self) -> &ControlStatus {
        &self.status
    }

    /// Sets a new goal configuration (full length); it takes effect at the next tick, from
    /// whatever velocity and acceleration the robot has. Rejected when outside the limits,
    /// not finite, or in collision.
    pub fn set_goal(&mut self, goal: &[f64]) -> Result<(), ControlError> {
        self.check_vector("goal", goal)?;
        self.set_target(&JointState::at_rest(goal))
    }

    /// Sets a target state (full length): a configuration to pass at velocity `target.qd`
    /// and acceleration `target.qdd`: a waypoint of a planned path
    /// ([`crate::planner::Plan::targets`], acceleration zero), a sample of a trajectory; at
    /// rest, a goal. Takes effect at the next tick;
    /// the status turns [`ControlStatus::Reached`] on the tick the target state is reached,
    /// which for a moving target is the moment to set the next one. Rejected when outside
    /// the position or velocity limits, not finite, or in collision.
    pub fn set_target(&mut self, target: &JointState) -> Result<(), ControlError> {
        let goal = &target.q;
        self.check_vector("goal", goal)?;
        self.check_vector("target velocity", &target.qd)?;
        self.check_vector("target acceleration", &target.qdd)?;
        for (i, &d) in self.limits.dofs.iter().enumerate() {
            if target.qd[d].abs() > self.limits.velocity[i] * (1.0 + 1e-9) {
                return Err(ControlError::Goal(format!(
                    "joint {d}'s target velocity {} is beyond its limit {}",
                    target.qd[d], self.limits.velocity[i]
                )));
            }
            if target.qdd[d].abs() > self.limits.acceleration[i] * (1.0 + 1e-9) {
                return Err(ControlError::Goal(format!(
                    "joint {d}'s target acceleration {} is beyond its limit {}",
                    target.qdd[d], self.limits.acceleration[i]
                )));
            }
        }
        for (i, &d) in self.limits.dofs.iter().enumerate() {
            if goal[d] < self.limits.lower[i] || goal[d] > self.limits.upper[i] {
                return Err(ControlError::Goal(format!(
                    "joint {d} = {} is outside [{}, {}]",
                    goal[d], self.limits.lower[i], self.limits.upper[i]
                )));
            }
        }
        if let Some((c, data)) = &mut self.checker
            && let Some((a, b)) = c.first_collision(data, goal)?
        {
            return Err(ControlError::Goal(format!(
                "in collision (`{}` against `{}`)",
                c.body_name(a),
                c.body_name(b)
            )));
        }
        // From rest to rest the motion is the straight joint-space line the planner checked
        // (phase synchronisation); otherwise time synchronised, as the planner's via
        // segments ([`crate::trajectory::TrajectoryGenerator::through`]).
        let at_rest = !self.moving
            && self
                .limits
                .dofs
                .iter()
                .all(|&d| target.qd[d] == 0.0 && target.qdd[d] == 0.0);
        self.input.synchronization = if at_rest {
            Synchronization::Phase
        } else {
            Synchronization::Time
        };
        self.goal = Some(target.clone());
        self.status = ControlStatus::Tracking;
        Ok(())
    }

    /// Requests a safe stop (braking to rest, then holding).
    pub fn stop(&mut self) {
        self.status = ControlStatus::Stopping(StopReason::Requested);
    }

    fn check_vector(&self, what: &'static str, v: &[f64]) -> Result<(), ControlError> {
        if v.len() != self.model.nq() {
            return Err(ControlError::BadInput {
                what,
                reason: format!("{} values, the model has {}", v.len(), self.model.nq()),
            });
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(ControlError::BadInput {
                what,
                reason: format!("value {i} is not finite"),
            });
        }
        Ok(())
    }

    /// One control tick: reads the measured state, writes the command for the next tick.
    pub fn tick(&mut self, measured: &JointState, out: &mut Command) -> Result<(), ControlError> {
        self.check_vector("measured q", &measured.q)?;
        self.check_vector("measured qd", &measured.qd)?;
        self.check_vector("measured qdd", &measured.qdd)?;
        out.q.clone_from(&measured.q);
        out.qd.iter_mut().for_each(|v| *v = 0.0);
        out.qdd.iter_mut().for_each(|v| *v = 0.0);
        let n = self.limits.dofs.len();
        for i in 0..n {
            let d = self.limits.dofs[i];
            self.input.current_position[i] = measured.q[d];
            self.input.current_velocity[i] = measured.qd[d];
            self.input.current_acceleration[i] = measured.qdd[d];
        }
        if let (ControlStatus::Tracking | ControlStatus::Reached, Some(goal)) =
            (&self.status, &self.goal)
        {
            for i in 0..n {
                let d = self.limits.dofs[i];
                self.input.target_position[i] = goal.q[d];
                self.input.target_velocity[i] = goal.qd[d];
                self.input.target_acceleration[i] = goal.qdd[d];
            }
            let r = self.track.update(&mut self.input, &mut self.output);
            match r {
                RuckigResult::Working | RuckigResult::Finished => {
                    for i in 0..n {
                        let d = self.limits.dofs[i];
                        out.q[d] = self.output.new_position[i];
                        out.qd[d] = self.output.new_velocity[i];
                        out.qdd[d] = self.output.new_acceleration[i];
                    }
                    match self.check_command(out)? {
                        None => {
                            self.status = if r == RuckigResult::Finished {
                                ControlStatus::Reached
                            } else {
                                ControlStatus::Tracking
                            };
                            out.status = self.status.clone();
                            self.moving = self.commands_motion(out);
                            return Ok(());
                        }
                        Some(reason) => self.status = ControlStatus::Stopping(reason),
                    }
                }
                other => {
                    self.status = ControlStatus::Stopping(StopReason::Ruckig(format!("{other:?}")));
                }
            }
        }
        match self.status.clone() {
            ControlStatus::Stopping(reason) => {
                self.brake_step(measured, out)?;
                let at_rest = self
                    .limits
                    .dofs
                    .iter()
                    .all(|&d| out.qd[d] == 0.0 && out.qdd[d] == 0.0);
                if at_rest {
                    self.status = ControlStatus::Stopped(reason);
                }
            }
            ControlStatus::Idle | ControlStatus::Stopped(_) => {
                // Holding: brake whatever motion is measured (none for a robot at rest).
                self.brake_step(measured, out)?;
            }
            ControlStatus::Tracking | ControlStatus::Reached => {}
        }
        out.status = self.status.clone();
        self.moving = self.commands_motion(out);
        Ok(())
    }

    fn commands_motion(&self, out: &Command) -> bool {
        self.limits
            .dofs
            .iter()
            .any(|&d| out.qd[d] != 0.0 || out.qdd[d] != 0.0)
    }

    /// The next command of the fastest jerk-limited stop from the measured state.
    fn brake_step(&mut self, measured: &JointState, out: &mut Command) -> Result<(), ControlError> {
        let dofs = &self.limits.dofs;
        let moving = dofs
            .iter()
            .any(|&d| measured.qd[d] != 0.0 || measured.qdd[d] != 0.0);
        if !moving {
            return Ok(());
        }
        for (i, &d) in dofs.iter().enumerate() {
            self.brake_input.current_position[i] = measured.q[d];
            self.brake_input.current_velocity[i] = measured.qd[d];
            self.brake_input.current_acceleration[i] = measured.qdd[d];
            self.brake_input.target_position[i] = measured.q[d];
            self.brake_input.target_velocity[i] = 0.0;
            self.brake_input.target_acceleration[i] = 0.0;
        }
        let r = self
            .brake
            .update(&mut self.brake_input, &mut self.brake_output);
        if let Some(code) = crate::trajectory::RuckigCode::of(&r) {
            return Err(ControlError::Trajectory(TrajectoryError::Ruckig {
                stage: Some("braking"),
                code,
            }));
        }
        for (i, &d) in dofs.iter().enumerate() {
            out.q[d] = self.brake_output.new_position[i];
            let (v, a) = (
                self.brake_output.new_velocity[i],
                self.brake_output.new_acceleration[i],
            );
            // Snap the last braking step onto rest.
            let tiny = v.abs() < 1e-12 && a.abs() < 1e-12;
            out.qd[d] = if tiny { 0.0 } else { v };
            out.qdd[d] = if tiny { 0.0 } else { a };
        }
        Ok(())
    }

    /// `None` when the command passes every check, else why not.
    fn check_command(&mut self, cmd: &Command) -> Result<Option<StopReason>, ControlError> {
        let l = &self.limits;
        const TOL: f64 = 1e-9;
        let mut moving = false;
        for (i, &d) in l.dofs.iter().enumerate() {
            let (q, v, a) = (cmd.q[d], cmd.qd[d], cmd.qdd[d]);
            let limit = |kind| Some(StopReason::Limit { joint: d, kind });
            if q < l.lower[i] - TOL || q > l.upper[i] + TOL {
                return Ok(limit("position"));
            }
            if v.abs() > l.velocity[i] * (1.0 + TOL) {
                return Ok(limit("velocity"));
            }
            if a.abs() > l.acceleration[i] * (1.0 + TOL) {
                return Ok(limit("acceleration"));
            }
            moving |= v != 0.0 || a != 0.0;
        }
        // Where the safe stop from this command would end (the braking `brake_step` does):
        // inside the limits (viable) and, below, collision-free.
        self.stop_q.clone_from(&cmd.q);
        if moving {
            for (i, &d) in l.dofs.iter().enumerate() {
                self.stop_input.current_position[i] = cmd.q[d];
                self.stop_input.current_velocity[i] = cmd.qd[d];
                self.stop_input.current_acceleration[i] = cmd.qdd[d];
                self.stop_input.target_position[i] = cmd.q[d];
                self.stop_input.target_velocity[i] = 0.0;
                self.stop_input.target_acceleration[i] = 0.0;
            }
            let r = self
                .stop_ruckig
                .calculate(&mut self.stop_input, &mut self.stop_traj);
            if !matches!(r, RuckigResult::Working | RuckigResult::Finished) {
                return Ok(Some(StopReason::Ruckig(format!(
                    "no stop from the command: {r:?}"
                ))));
            }
            let (end, _, _) = self.stop_traj.at_time(self.stop_traj.get_duration());
            for (i, &d) in l.dofs.iter().enumerate() {
                if end[i] < l.lower[i] - TOL || end[i] > l.upper[i] + TOL {
                    return Ok(Some(StopReason::Limit {
                        joint: d,
                        kind: "viability",
                    }));
                }
                self.stop_q[d] = end[i];
            }
        }
        if let Some((c, data)) = &mut self.checker {
            if let Some((a, b)) = c.first_collision(data, &cmd.q)? {
                return Ok(Some(collision(c, a, b)));
            }
            // Look ahead: where that stop ends must be free too, so that the controller
            // starts braking while a stop is still free.
            if moving
                && self.look_ahead
                && let Some((a, b)) = c.first_collision(data, &self.stop_q)?
            {
                return Ok(Some(collision(c, a, b)));
            }
        }
        Ok(None)
    }
}
