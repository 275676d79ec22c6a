//! The executor: a planned motion run through the 1 kHz [`Controller`] against the simulator.
//!
//! Every tick reads the measured joint state from [`Sim`], lets [`Controller::tick`] re-plan
//! the rest of the motion toward the current target with ruckig's online update (from the
//! last command while the arm follows it within [`ExecutorOptions::resync_rad`], from the
//! measured positions and velocities when it does not: a push, a contact) and check the command (limits, viability, collisions with the scene as it
//! was when the motion was planned, the object in the hand attached), sends the command with
//! its acceleration feed-forward, and steps the simulator. The targets are the planned
//! path's waypoints with their via velocities ([`Plan::targets`]): when the controller
//! reaches one it takes the next at once, so the arm does not stop between them, and a new
//! plan ([`Executor::follow`]) takes effect from the moving state. A failed check is a safe
//! stop: the controller brakes to rest and the motion ends [`MotionEnd::Stopped`] with the
//! reason.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use astra_control::planner::{PlanOptions, Planner};
//! use astra_control::{Scene, trajectory::JointState};
//! use astra_physics::{Sim, SimOptions};
//! use astra_scenarios::executor::{Executor, ExecutorOptions};
//! let panda = astra_robots::panda();
//! let scene = Scene::default();
//! let ready = panda.configuration("ready").unwrap().to_vec();
//! let mut sim = Sim::new(&panda, &scene, &ready, &SimOptions::default())?;
//! let mut goal = ready.clone();
//! goal[0] += 0.5;
//! let mut planner = Planner::new(&panda, &scene, PlanOptions::default())?;
//! let plan = planner.plan_to_config(&JointState::at_rest(&ready), &goal)?;
//! let mut exec = Executor::new(&panda, planner.checker().clone(), ExecutorOptions::default())?;
//! exec.follow(&plan)?;
//! let report = exec.run(&mut sim, f64::INFINITY, &mut |_| false)?;
//! println!("{:?} in {:.2} s, tracking within {:.2e} rad", report.end, report.duration, report.max_tracking_error);
//! # Ok(())
//! # }
//! ```

use astra_control::CollisionChecker;
use astra_control::controller::{
    Command, ControlError, ControlStatus, Controller, ControllerOptions, StopReason,
};
use astra_control::planner::Plan;
use astra_control::trajectory::JointState;
use astra_physics::{Sim, SimError};
use astra_robots::RobotModel;

/// The longest a safe stop may brake before [`Executor::run`] returns anyway (s).
const MAX_BRAKING_S: f64 = 2.0;

/// Options of the [`Executor`].
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutorOptions {
    /// Scale on the velocity, acceleration and jerk limits, in `(0, 1]` (the plan's own:
    /// [`astra_control::planner::PlanOptions::limit_scale`]).
    pub limit_scale: f64,
    /// How long the goal is held after it is reached, so the arm settles on it (s).
    pub settle_s: f64,
    /// How far (rad; rad/s: ten times it) the measured state may be from the last command
    /// before the controller re-plans from the measured state instead of the command.
    pub resync_rad: f64,
    /// How long past the plan's own duration a motion may go on before it ends
    /// [`MotionEnd::Blocked`] (s): the arm pressed against something it cannot move.
    pub patience_s: f64,
    /// The control period (s): the simulator's step.
    pub dt: f64,
}

impl Default for ExecutorOptions {
    fn default() -> Self {
        Self {
            limit_scale: 1.0,
            settle_s: 0.1,
            resync_rad: 0.01,
            patience_s: 1.0,
            dt: 0.001,
        }
    }
}

/// How a motion ended.
#[derive(Debug, Clone, PartialEq)]
pub enum MotionEnd {
    /// At the goal, held for [`ExecutorOptions::settle_s`].
    Reached,
    /// A check failed: the arm braked to rest where it is.
    Stopped(StopReason),
    /// The time limit came first (the arm may be moving).
    TimedOut,
    /// The watcher asked to stop following (the arm may be moving).
    Interrupted,
    /// The goal was not reached [`ExecutorOptions::patience_s`] after the plan's duration
    /// (something the arm presses against holds it back): the arm braked to rest where it is.
    Blocked,
}

/// What a motion did.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionReport {
    /// How it ended.
    pub end: MotionEnd,
    /// The largest joint tracking error over it (rad): the measured position after each step
    /// against the command of that step.
    pub max_tracking_error: f64,
    /// Simulated time spent (s).
    pub duration: f64,
    /// Control ticks (simulator steps).
    pub ticks: usize,
}

/// Errors of the executor: bad inputs or a simulator failure (a failed check is a
/// [`MotionEnd::Stopped`], not an error).
#[derive(Debug, thiserror::Error)]
pub enum ExecError {
    /// The controller refused an input (a target outside the limits, a wrong length).
    #[error(transparent)]
    Control(#[from] ControlError),
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The simulator's robot is not the executor's.
    #[error("the simulator's robot has {sim} joints, the executor's {executor}")]
    Model {
        /// The simulator's configuration length.
        sim: usize,
        /// The executor's.
        executor: usize,
    },
    /// The simulator's period is not the controller's.
    #[error("the simulator steps {sim} s, the controller {controller} s")]
    Period {
        /// The simulator's step.
        sim: f64,
        /// The controller's period.
        controller: f64,
    },
}

/// Runs planned motions through the [`Controller`] against a [`Sim`] (see the module docs).
pub struct Executor {
    controller: Controller,
    options: ExecutorOptions,
    targets: Vec<JointState>,
    next: usize,
    /// Ticks since the targets were set, and how many they should take (the plan's
    /// duration).
    ticks: usize,
    expected_ticks: usize,
    /// The state the controller re-plans from ([`Self::sync_state`]).
    state: JointState,
    /// Whether `state` holds a command the arm is following.
    synced: bool,
    resyncs: u64,
    cmd: Command,
    /// Measurement buffers (no allocation per tick).
    measured_q: Vec<f64>,
    measured_qd: Vec<f64>,
}

impl std::fmt::Debug for Executor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Executor")
            .field("targets", &self.targets.len())
            .field("next", &self.next)
            .field("status", self.controller.status())
            .finish()
    }
}

impl Executor {
    /// An executor for `model` whose controller checks collisions with `checker` (the
    /// planner's for the motion: [`astra_control::planner::Planner::checker`]).
    pub fn new(
        model: &RobotModel,
        checker: CollisionChecker,
        options: ExecutorOptions,
    ) -> Result<Self, ExecError> {
        let controller = Controller::with_checker(
            model,
            checker,
            ControllerOptions {
                limit_scale: options.limit_scale,
                dt: options.dt,
                ..ControllerOptions::default()
            },
        )?;
        let nq = model.nq();
        Ok(Self {
            controller,
            options,
            targets: Vec::new(),
            next: 0,
            ticks: 0,
            expected_ticks: 0,
            state: JointState::at_rest(&vec![0.0; nq]),
            synced: false,
            resyncs: 0,
            cmd: Command::new(nq),
            measured_q: Vec::with_capacity(nq),
            measured_qd: Vec::with_capacity(nq),
        })
    }

    /// The controller's status.
    pub fn status(&self) -> &ControlStatus {
        self.controller.status()
    }

    /// The last command sent to the simulator.
    pub fn command(&self) -> &Command {
        &self.cmd
    }

    /// Follows `plan` from now on: its first target takes effect at the next tick, from
    /// whatever state the arm is in (moving or not).
    pub fn follow(&mut self, plan: &Plan) -> Result<(), ExecError> {
        self.follow_targets(&plan.targets, plan.trajectory.duration())
    }

    /// [`Self::follow`] for a list of target states (the last at rest) that should take
    /// `expected_s` seconds.
    pub fn follow_targets(
        &mut self,
        targets: &[JointState],
        expected_s: f64,
    ) -> Result<(), ExecError> {
        match targets.first() {
            Some(first) => self.controller.set_target(first)?,
            // Nothing to follow: hold where the arm is (braking a moving one).
            None => self.controller.stop(),
        }
        self.targets = targets.to_vec();
        self.next = 0;
        self.ticks = 0;
        let dt = self.controller.dt();
        self.expected_ticks =
            ((expected_s.max(0.0) + self.options.patience_s.max(0.0)) / dt).ceil() as usize;
        Ok(())
    }

    /// Brakes to rest (a requested safe stop) at the next ticks.
    pub fn stop(&mut self) {
        self.targets.clear();
        self.next = 0;
        self.controller.stop();
    }

    /// The state the controller re-plans from: the last command while the measured state
    /// follows it (within [`ExecutorOptions::resync_rad`] and ten times that in rad/s), so
    /// that the motion is the planned one and the drives' small lag does not re-time it;
    /// otherwise (the first tick, a push, a contact) the measured state, its velocities
    /// clamped into the limits, at zero acceleration. Whether it followed the command.
    fn sync_state(&mut self, q: &[f64], qd: &[f64]) -> bool {
        let limits = self.controller.limits();
        let tol = self.options.resync_rad;
        let follows = self.synced
            && limits.dofs.iter().all(|&d| {
                (q[d] - self.state.q[d]).abs() <= tol
                    && (qd[d] - self.state.qd[d]).abs() <= 10.0 * tol
            });
        if follows {
            // Joints the controller does not move (the fingers) are measured.
            for d in 0..q.len() {
                if !limits.dofs.contains(&d) {
                    self.state.q[d] = q[d];
                    self.state.qd[d] = qd[d];
                }
            }
            return true;
        }
        self.resyncs += u64::from(self.synced);
        self.state.q.copy_from_slice(q);
        self.state.qd.copy_from_slice(qd);
        for (i, &d) in limits.dofs.iter().enumerate() {
            let v = limits.velocity[i] * (1.0 - 1e-6);
            self.state.qd[d] = qd[d].clamp(-v, v);
        }
        // The simulator measures no acceleration; an old command's (a push changed it) could
        // make overshooting a velocity limit inevitable.
        self.state.qdd.fill(0.0);
        false
    }

    /// How many times the controller re-planned from the measured state because the arm had
    /// left its command by more than [`ExecutorOptions::resync_rad`] (pushes, contacts).
    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }

    /// Whether the last target has been reached (or there is none).
    fn at_goal(&self) -> bool {
        self.next + 1 >= self.targets.len()
            && matches!(
                self.controller.status(),
                ControlStatus::Reached | ControlStatus::Idle
            )
    }

    /// One control tick: measure, [`Controller::tick`], command, step. Returns the tracking
    /// error of the step (rad).
    pub fn tick(&mut self, sim: &mut Sim) -> Result<f64, ExecError> {
        if (sim.dt() - self.controller.dt()).abs() > 1e-12 {
            return Err(ExecError::Period {
                sim: sim.dt(),
                controller: self.controller.dt(),
            });
        }
        let mut q = std::mem::take(&mut self.measured_q);
        let mut qd = std::mem::take(&mut self.measured_qd);
        sim.joint_positions_into(&mut q);
        sim.joint_velocities_into(&mut qd);
        if q.len() != self.state.q.len() {
            return Err(ExecError::Model {
                sim: q.len(),
                executor: self.state.q.len(),
            });
        }
        let follows = self.sync_state(&q, &qd);
        // Re-planned from a pushed state: its stop says where the push would take the arm, so
        // only the command itself is checked for collisions this tick.
        self.controller.set_look_ahead(follows);
        self.controller.tick(&self.state, &mut self.cmd)?;
        self.ticks += 1;
        // A via waypoint reached: on to the next at once (from this tick's state).
        if self.cmd.status == ControlStatus::Reached && self.next + 1 < self.targets.len() {
            self.next += 1;
            self.controller.set_target(&self.targets[self.next])?;
        }
        sim.command_with_acceleration(&self.cmd.q, &self.cmd.qd, &self.cmd.qdd)?;
        self.state.q.clone_from(&self.cmd.q);
        self.state.qd.clone_from(&self.cmd.qd);
        self.state.qdd.clone_from(&self.cmd.qdd);
        self.synced = true;
        sim.step()?;
        sim.joint_positions_into(&mut q);
        let error = self
            .controller
            .limits()
            .dofs
            .iter()
            .map(|&d| (q[d] - self.cmd.q[d]).abs())
            .fold(0.0, f64::max);
        self.measured_q = q;
        self.measured_qd = qd;
        Ok(error)
    }

    /// Ticks until the goal is reached and held for [`ExecutorOptions::settle_s`], a check
    /// stops the arm (it brakes to rest first, 2 s at most), the goal is not reached
    /// [`ExecutorOptions::patience_s`] after the plan's duration ([`MotionEnd::Blocked`],
    /// braking too), the simulator's clock reaches `time_limit_s`, or `watch` (called after
    /// every step) returns `true`.
    pub fn run(
        &mut self,
        sim: &mut Sim,
        time_limit_s: f64,
        watch: &mut dyn FnMut(&mut Sim) -> bool,
    ) -> Result<MotionReport, ExecError> {
        let t0 = sim.time();
        let mut report = MotionReport {
            end: MotionEnd::Reached,
            max_tracking_error: 0.0,
            duration: 0.0,
            ticks: 0,
        };
        let settle = (self.options.settle_s.max(0.0) / sim.dt()).round() as usize;
        let mut held = 0;
        let mut blocked = false;
        // Ticks spent braking: a stop that never comes to rest (an arm pushed on and on) ends
        // the motion after MAX_BRAKING_S anyway.
        let mut braking = 0usize;
        let max_braking = (MAX_BRAKING_S / sim.dt()).ceil() as usize;
        loop {
            if sim.time() >= time_limit_s {
                report.end = MotionEnd::TimedOut;
                break;
            }
            let e = self.tick(sim)?;
            report.ticks += 1;
            report.max_tracking_error = report.max_tracking_error.max(e);
            if watch(sim) {
                report.end = MotionEnd::Interrupted;
                break;
            }
            let status = self.controller.status().clone();
            if let ControlStatus::Stopped(reason) | ControlStatus::Stopping(reason) = &status {
                braking += 1;
                if matches!(status, ControlStatus::Stopped(_)) || braking > max_braking {
                    report.end = match (reason, blocked) {
                        (StopReason::Requested, true) => MotionEnd::Blocked,
                        _ => MotionEnd::Stopped(reason.clone()),
                    };
                    break;
                }
            }
            if !blocked
                && !self.at_goal()
                && !self.targets.is_empty()
                && self.ticks > self.expected_ticks
            {
                blocked = true;
                self.stop();
            }
            if self.at_goal() {
                held += 1;
                if held > settle {
                    break;
                }
            } else {
                held = 0;
            }
        }
        report.duration = sim.time() - t0;
        Ok(report)
    }
}
