//! The episode loop: observe → policy → plan (optimisation layer) → execute in the simulator
//! until the keypose is reached, fails or is preempted → next decision.
//!
//! A [`Policy`] sees [`Observation`]s and answers [`Keypose`]s: go to this TCP pose, then
//! open or close the hand. The runner plans each motion with [`astra_control::planner::Planner`] in the
//! scene as it is now (objects where the simulator has them; an object the hand holds is
//! attached to the hand; objects the hand would touch at the goal, i.e. the one it is about
//! to grasp, are left out of the goal's checks; a goal straight along the TCP's axis with the
//! same orientation, an approach, lift or lowering, is a straight tool-axis line; a lift that
//! starts touching the table under the grasped object leaves that contact out of the line's
//! checks), executes it through the 1 kHz [`crate::executor`] with the Controller in the
//! loop (the only way a motion reaches the simulator's joint drives: every tick re-plans the
//! rest of the motion from the measured state and checks the command), then runs the
//! gripper: `Close` is a force-limited grasp (20 N), `Open` opens to the full width. A motion is **preempted** when the object the hand held at its start falls
//! out of the hand (30 ms not held): the arm stops where it is and the policy decides again,
//! which is what keeps regrasp loops tight. An episode ends on success, after
//! [`EpisodeParams::max_decision_steps`] decisions, or at its time limit.
//!
//! **Success**: the target rests (speed < 2 cm/s) inside the container (within its walls or
//! rim radius, above its floor, at most 5 cm over its rim), touching neither finger.

use std::time::Instant;

use astra_control::planner::{PlanOptions, Planner};
use astra_control::trajectory::JointState;
use astra_physics::{Sim, SimError, SimOptions};
use astra_robots::RobotModel;
use nalgebra::{IsometryMatrix3, Point3, Translation3, Vector3};

use crate::action::{Gripper, Keypose};
use crate::catalogue::{Interior, Size};
use crate::sample::EpisodeSetup;

/// Grasp force (N).
pub const GRASP_FORCE: f64 = 20.0;
/// Finger speed (m/s).
pub const FINGER_SPEED: f64 = 0.1;
/// Fraction of the joint velocity, acceleration and jerk limits for motions with the hand
/// empty.
pub const FREE_SPEED: f64 = 0.5;
/// The same with an object in the hand.
pub const CARRY_SPEED: f64 = 0.3;
/// A hand within this much of its largest opening (m) is open: it holds nothing.
const OPEN_SLACK: f64 = 0.005;

/// The hand's full opening (m): what `Open` and a grasp disturbance open the fingers to, and
/// the widest a grasp closes from.
const OPEN_WIDTH_M: f64 = 0.08;

/// How long the held object may be out of the hand before the motion carrying it is
/// preempted (s).
const LOST_FOR_S: f64 = 0.03;

/// How long the fingers may take to settle after a gripper command (s), at least
/// ([`GRIPPER_MIN_S`]), and the window whose width change (below [`GRIPPER_STEADY_M`]) means
/// they stopped (s).
const GRIPPER_MAX_S: f64 = 1.0;
const GRIPPER_MIN_S: f64 = 0.1;
const GRIPPER_WINDOW_S: f64 = 0.05;
const GRIPPER_STEADY_M: f64 = 1e-4;

/// How long the objects settle after the fingers stop (s; a release drops the object).
const OBJECTS_SETTLE_S: f64 = 0.2;

/// Simulator steps in `seconds` (at least one).
fn steps(sim: &Sim, seconds: f64) -> usize {
    ((seconds / sim.dt()).round() as usize).max(1)
}

/// What an observed object is.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectObservation {
    /// Its body name.
    pub name: String,
    /// Catalogue kind (`apple`, `bin`, ...).
    pub kind: String,
    /// Colour name.
    pub color: String,
    /// Size word (containers: regular).
    pub size: Size,
    /// Its lengths relative to the catalogue's shape: the size's [`Size::scale`] times the
    /// split's scale jitter ([`crate::suite::Split::scale`]; 1 without one).
    pub scale: f64,
    /// Its height's further factor: the split's height jitter
    /// ([`crate::suite::Split::stretch`]; 1 without one, and for shapes that do not stretch).
    pub stretch: f64,
    /// Whether it is the container kind of thing.
    pub is_container: bool,
    /// `X_WO`.
    pub pose: IsometryMatrix3<f64>,
    /// Linear velocity (m/s).
    pub velocity: Vector3<f64>,
}

impl ObjectObservation {
    /// The drawn body `label` observed at `pose`, moving at `velocity`.
    pub fn of(
        label: &crate::sample::BodyLabel,
        pose: IsometryMatrix3<f64>,
        velocity: Vector3<f64>,
    ) -> Self {
        Self {
            name: label.name.clone(),
            kind: label.kind.clone(),
            color: label.color.clone(),
            size: label.size,
            scale: label.scale,
            stretch: label.stretch,
            is_container: label.is_container,
            pose,
            velocity,
        }
    }

    /// `small red apple`, `blue bin`.
    pub fn words(&self) -> String {
        object_words(self.size, &self.color, &self.kind)
    }
}

/// An object's words: its size word (if not regular), colour and kind (`small red apple`).
pub(crate) fn object_words(size: Size, color: &str, kind: &str) -> String {
    let mut w = Vec::new();
    if let Some(s) = size.word() {
        w.push(s.to_string());
    }
    w.push(color.to_string());
    w.push(kind.replace('_', " "));
    w.join(" ")
}

/// What the policy sees before a decision.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Simulated time (s).
    pub time: f64,
    /// Joint positions.
    pub q: Vec<f64>,
    /// `X_WT`: the TCP pose.
    pub tcp: IsometryMatrix3<f64>,
    /// Finger opening (m).
    pub gripper_width: f64,
    /// The gripper's grasp status (both fingers in contact, width within the epsilons).
    pub grasped: bool,
    /// The objects and the container.
    pub objects: Vec<ObjectObservation>,
    /// Name of the object lifted in the hand, if any.
    pub held: Option<String>,
}

impl Observation {
    /// An object by name.
    pub fn object(&self, name: &str) -> Option<&ObjectObservation> {
        self.objects.iter().find(|o| o.name == name)
    }
}

/// How a decision's execution ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The keypose was reached and the gripper command carried out.
    Reached,
    /// No plan: the reason.
    PlanningFailed(String),
    /// The held object fell out of the hand during the motion; the arm stopped.
    Preempted,
    /// The episode's time limit came during the motion.
    TimedOut,
    /// A check of the controller failed during the motion (a command
    /// that would collide with the static scene or break a limit): the arm braked to a safe
    /// stop where it is. The reason.
    Stopped(String),
    /// The object the motion went for moved by more than [`EpisodeParams::redecide_m`]
    /// during it: the policy decides again at once, with the arm
    /// still moving, and the next motion starts from that moving state (the controller
    /// re-plans from the measured state every tick); where no motion is planned from there,
    /// the arm brakes to rest and plans again. What moved and how far.
    Interrupted(String),
}

impl Outcome {
    /// Its name in records and datasets: `reached`, `planning_failed`, `preempted`,
    /// `timed_out`, `stopped`, `interrupted`.
    pub fn kind(&self) -> &'static str {
        match self {
            Outcome::Reached => "reached",
            Outcome::PlanningFailed(_) => "planning_failed",
            Outcome::Preempted => "preempted",
            Outcome::TimedOut => "timed_out",
            Outcome::Stopped(_) => "stopped",
            Outcome::Interrupted(_) => "interrupted",
        }
    }

    /// What it says beyond its kind (the planner's reason, the failed check, what moved).
    pub fn detail(&self) -> Option<&str> {
        match self {
            Outcome::PlanningFailed(m) | Outcome::Stopped(m) | Outcome::Interrupted(m) => Some(m),
            Outcome::Reached | Outcome::Preempted | Outcome::TimedOut => None,
        }
    }
}

/// How an episode's motions run, as episode records, eval results and datasets name it: every
/// motion goes through the executor ([`crate::executor`]): every tick the Controller re-plans
/// the rest of the motion from the measured state and checks the command (limits, viability,
/// and collisions, with look-ahead, against the static scene as planned: table, container,
/// the robot itself and the object in the hand). Movable objects (distractors, the target)
/// are left out of those checks: the planner keeps clear of them, and touching one is
/// manipulation, not a fault, so a push from a neighbour does not stop the arm. A failed
/// check is a safe stop ([`Outcome::Stopped`]); a motion held back past its plan by what it
/// presses on (a grasp on an object's top) ends there, and the gripper command follows.
///
/// Results and datasets that name no runner, or `open-loop`, were made by the runner that
/// sampled each planned trajectory into the drives unchecked, removed after commit 034f5f4
/// (check that commit out to reproduce them).
pub const RUNNER: &str = "controller";

/// What bounds an episode and how it runs.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeParams {
    /// Policy decisions at most.
    pub max_decision_steps: usize,
    /// Simulated seconds at most.
    pub time_limit_s: f64,
    /// How far (m) the object a motion goes for (the one nearest
    /// its goal horizontally, within 10 cm, while the hand holds nothing) may move during it
    /// before the motion is interrupted and the policy asked again ([`Outcome::Interrupted`]).
    pub redecide_m: f64,
    /// The simulator's settings ([`crate::Suite::rolling_resistance`] sets its rolling
    /// resistance; the rest are [`SimOptions::default`]).
    pub sim: SimOptions,
    /// A goal of the empty hand that touches the object it goes for (the one nearest the goal
    /// horizontally) with more than the fingers, and so cannot be planned as it is, is moved
    /// back along its approach axis until only the fingers do ([`StepRecord::raised_m`]; off by default,
    /// [`crate::Suite::raise_grasps`] turns it on): an empty hand never drives its palm into
    /// what it is about to grasp. Measured on the built-in checkpoint, whose grasps of tall
    /// objects are too low, it changed nothing beyond the noise (BENCHMARKS.md, "Raised
    /// grasps"): the policy's next decisions undo it.
    pub raise_grasps: bool,
}

/// [`EpisodeParams::redecide_m`] by default (m).
pub const REDECIDE_M: f64 = 0.01;

/// Success: the target inside the container's interior, grown by this (m) ...
const IN_CONTAINER_M: f64 = 0.05;
/// ... slower than this (m/s), and touched by no finger.
const AT_REST_M_S: f64 = 0.02;

/// A joint faster than this (rad/s) means the arm moves (an arm disturbance waits for it).
const ARM_MOVING_RAD_S: f64 = 0.1;

/// How high over where it rested a held target counts as lifted (m; a grasp disturbance).
const LIFTED_M: f64 = 0.03;

/// How near its goal (horizontally, m) the object a motion goes for must be.
const WATCH_RADIUS_M: f64 = 0.1;

impl EpisodeParams {
    /// The simulator's settings that have changed the episodes of this project's suites
    /// beyond the suite's content (the others are `SimOptions`' defaults, which episodes do not
    /// change), as result files record them ([`crate::results::EvalRun::simulator`]):
    /// `rolling_resistance=0.001 robot_without_margin=true`, and ` raise_grasps=true` after it
    /// where the executor raises grasps ([`EpisodeParams::raise_grasps`]).
    pub fn simulator(&self) -> String {
        format!(
            "rolling_resistance={} robot_without_margin={}{}",
            self.sim.rolling_resistance,
            self.sim.robot_without_margin,
            if self.raise_grasps {
                " raise_grasps=true"
            } else {
                ""
            }
        )
    }

    /// A suite's limits ([`crate::Suite::max_decision_steps`], [`crate::Suite::time_limit_s`]).
    pub fn of(suite: &crate::Suite) -> Self {
        Self {
            max_decision_steps: suite.max_decision_steps,
            time_limit_s: suite.time_limit_s,
            redecide_m: REDECIDE_M,
            sim: SimOptions {
                rolling_resistance: suite
                    .rolling_resistance
                    .unwrap_or(SimOptions::default().rolling_resistance),
                ..SimOptions::default()
            },
            raise_grasps: suite.raise_grasps,
        }
    }
}

/// One decision.
#[derive(Debug, Clone)]
pub struct StepRecord {
    /// What the policy saw.
    pub observation: Observation,
    /// What it answered.
    pub action: Keypose,
    /// How it ended.
    pub outcome: Outcome,
    /// The expert's keypose for this observation when an expert labelled the step (DART,
    /// DAgger: [`crate::expert::Labelled`]); what a learner should have answered.
    pub label: Option<Keypose>,
    /// Who chose the executed action, when a policy says ([`Policy::take_label`]).
    pub actor: Option<Actor>,
    /// How far (m) the executor moved `action`'s goal back along its approach axis (the TCP's
    /// z) because the empty hand would have touched the object it goes for there with more
    /// than its fingers, its palm pressing on the top of what it was to grasp
    /// ([`EpisodeParams::raise_grasps`]); `None` when it went where it was asked.
    pub raised_m: Option<f64>,
}

impl StepRecord {
    /// The keypose the executor went to instead of [`StepRecord::action`], when it raised the
    /// goal ([`StepRecord::raised_m`]): the same gripper command at the pose moved back along
    /// its z axis.
    pub fn executed(&self) -> Option<Keypose> {
        self.raised_m.map(|m| Keypose {
            pose: self.action.pose * Translation3::new(0.0, 0.0, -m),
            gripper: self.action.gripper,
        })
    }
}

/// Who chose an executed keypose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actor {
    /// The scripted expert.
    Expert,
    /// A learned policy.
    Learner,
}

impl Actor {
    /// `expert` or `learner`.
    pub fn name(self) -> &'static str {
        match self {
            Actor::Expert => "expert",
            Actor::Learner => "learner",
        }
    }
}

/// What a labelling policy says of its last decision ([`Policy::take_label`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    /// The expert's keypose for the observation.
    pub keypose: Keypose,
    /// Who chose the keypose that was returned (and executed).
    pub actor: Actor,
}

/// A policy: anything that turns observations into keyposes.
pub trait Policy {
    /// Starts an episode.
    fn reset(&mut self, prompt: &str, observation: &Observation);
    /// The next keypose, given every step so far and the current observation.
    fn act(&mut self, history: &[StepRecord], observation: &Observation)
    -> Result<Keypose, String>;
    /// The expert's label of the last decision, when this policy labels its steps (the runner
    /// stores it in the step's record; a dataset trains on it). Default: none.
    fn take_label(&mut self) -> Option<Label> {
        None
    }
    /// Tells the policy that the keypose executed after its last answer was `keypose` instead
    /// (a β-mix of learner and expert executed the expert's; the executor raised the goal,
    /// [`EpisodeParams::raise_grasps`]), so that its history holds what happened. Default:
    /// nothing to do.
    fn executed_instead(&mut self, _keypose: &Keypose) -> Result<(), String> {
        Ok(())
    }
}

/// An episode's record.
#[derive(Debug, Clone)]
pub struct EpisodeRecord {
    /// Task name.
    pub task: String,
    /// Split.
    pub split: String,
    /// Seed.
    pub seed: u64,
    /// The prompt.
    pub prompt: String,
    /// The target object's body name.
    pub target: String,
    /// The container's body name.
    pub container: String,
    /// Whether it succeeded.
    pub success: bool,
    /// Decisions taken.
    pub decision_steps: usize,
    /// Grasps tried: `Close` commands carried out with the hand open before.
    pub grasp_attempts: usize,
    /// Grasp attempts after the first.
    pub regrasps: usize,
    /// Decisions whose motion could not be planned.
    pub planning_failures: usize,
    /// Simulated time (s).
    pub sim_time_s: f64,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// Why it ended without success (`None` on success).
    pub failure: Option<String>,
    /// Every decision.
    pub steps: Vec<StepRecord>,
    /// The observation at the end.
    pub final_observation: Observation,
    /// The split's disturbance, as applied.
    pub disturbance: Option<DisturbanceRecord>,
    /// The wall time of each of the policy's decisions (s; [`Policy::act`] where it answered,
    /// timed by [`run_episode`]: one per decision step; empty where an episode is stepped by
    /// hand).
    pub decision_times_s: Vec<f64>,
}

/// A disturbance as it happened in an episode ([`crate::suite::Disturbance`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DisturbanceRecord {
    /// `target`, `grasp` or `arm`.
    pub kind: &'static str,
    /// When it happened (s); `None` if it did not: the episode ended before it was due (a
    /// grasp disturbance needs a carry), or no free spot was found for a moved target.
    pub at_s: Option<f64>,
    /// How far the target was moved (m; a `target` disturbance; 0 for others).
    pub moved_m: f64,
    /// From the disturbance to the next time the hand held the target (s), if it did.
    pub recovered_s: Option<f64>,
}

/// Applies an episode's drawn disturbance (see [`crate::sample::DrawnDisturbance`]).
struct Disturber {
    /// Since when the target has been held lifted (a grasp disturbance).
    lifted_since: Option<f64>,
    pending: Option<crate::sample::DrawnDisturbance>,
    record: Option<DisturbanceRecord>,
    /// A simulator error from a step hook (returned after the motion).
    error: Option<SimError>,
}

impl Disturber {
    fn new(setup: &EpisodeSetup) -> Self {
        use crate::sample::DrawnDisturbance;
        Self {
            lifted_since: None,
            pending: setup.disturbance.clone(),
            record: setup.disturbance.as_ref().map(|d| DisturbanceRecord {
                kind: match d {
                    DrawnDisturbance::Target { .. } => "target",
                    DrawnDisturbance::Grasp { .. } => "grasp",
                    DrawnDisturbance::Arm { .. } => "arm",
                },
                at_s: None,
                moved_m: 0.0,
                recovered_s: None,
            }),
            error: None,
        }
    }

    /// Fires when it is due, or now with `now` (the hand is about to close for the first
    /// time), in the episode of `setup` with `model` and its `hand`.
    fn step(
        &mut self,
        (model, hand, setup): (&RobotModel, &Hand, &EpisodeSetup),
        sim: &mut Sim,
        now: bool,
    ) -> Result<(), SimError> {
        use crate::sample::DrawnDisturbance;
        match self.pending {
            None => Ok(()),
            Some(DrawnDisturbance::Target {
                at_s,
                distance,
                direction,
            }) => {
                if !now && sim.time() < at_s {
                    return Ok(());
                }
                self.pending = None;
                let moved = Self::move_target(model, setup, sim, distance, direction)?;
                if let Some(r) = &mut self.record
                    && moved > 0.0
                {
                    r.at_s = Some(sim.time());
                    r.moved_m = moved;
                }
                Ok(())
            }
            Some(DrawnDisturbance::Arm {
                at_s,
                force,
                direction,
            }) => {
                let moving = sim
                    .joint_velocities()
                    .iter()
                    .any(|v| v.abs() > ARM_MOVING_RAD_S);
                if sim.time() < at_s || !moving {
                    return Ok(());
                }
                self.pending = None;
                let hand = hand.link;
                let push = Vector3::new(direction.cos(), direction.sin(), 0.0) * force;
                sim.push_link(hand, push, crate::suite::ARM_PUSH_S)?;
                if let Some(r) = &mut self.record {
                    r.at_s = Some(sim.time());
                }
                Ok(())
            }
            Some(DrawnDisturbance::Grasp {
                after_s,
                speed,
                direction,
            }) => {
                let name = &setup.target;
                let rest_z = setup
                    .scene
                    .body(name)
                    .map_or(0.0, |b| b.pose.translation.vector.z);
                let lifted = hand.holds(sim, name)
                    && object_z(sim, name).is_some_and(|z| z >= rest_z + LIFTED_M);
                if !lifted {
                    self.lifted_since = None;
                    return Ok(());
                }
                let since = *self.lifted_since.get_or_insert(sim.time());
                if sim.time() - since < after_s {
                    return Ok(());
                }
                self.pending = None;
                let mass = setup.scene.body(name).and_then(|b| b.mass).unwrap_or(0.0);
                sim.gripper_move(OPEN_WIDTH_M, FINGER_SPEED)?;
                let push = Vector3::new(direction.cos(), direction.sin(), 0.0) * (mass * speed);
                sim.push_object(name, push)?;
                if let Some(r) = &mut self.record {
                    r.at_s = Some(sim.time());
                }
                Ok(())
            }
        }
    }

    /// Moves the target `distance` along `direction`, turning 45° at a time to a free spot
    /// (1 cm from every other body and from the robot, on the table's placement region).
    /// The distance moved (0 when no spot is free).
    fn move_target(
        model: &RobotModel,
        setup: &EpisodeSetup,
        sim: &mut Sim,
        distance: f64,
        direction: f64,
    ) -> Result<f64, SimError> {
        let name = &setup.target;
        let (Some((x, _)), Some(body)) = (sim.object_state(name), setup.scene.body(name)) else {
            return Ok(0.0);
        };
        let placement = crate::sample::Placement::default();
        let q = sim.joint_positions();
        let others: Vec<(IsometryMatrix3<f64>, &astra_control::scene::SceneBody)> = setup
            .scene
            .bodies()
            .filter(|b| b.name != *name && b.name != "table" && b.name != "floor")
            .map(|b| (sim.object_state(&b.name).map_or(b.pose, |(p, _)| p), b))
            .collect();
        const CLEARANCE: f64 = 0.01;
        for k in 0..8 {
            // 0, +45°, -45°, +90°, ...
            let turn = ((k + 1) / 2) as f64 * if k % 2 == 1 { 1.0 } else { -1.0 };
            let a = direction + turn * std::f64::consts::FRAC_PI_4;
            let mut pose = x;
            pose.translation.vector += Vector3::new(a.cos(), a.sin(), 0.0) * distance;
            let c = pose.translation.vector;
            let [x0, y0, x1, y1] = placement.objects;
            let r = c.x.hypot(c.y);
            if !(x0..=x1).contains(&c.x)
                || !(y0..=y1).contains(&c.y)
                || r < placement.reach[0]
                || r > placement.reach[1]
            {
                continue;
            }
            let at = astra_robots::geometry::to_parry_pose(&pose);
            let clear_of_bodies = others.iter().all(|(p, b)| {
                parry3d::query::distance(
                    &at,
                    body.shape.as_ref(),
                    &astra_robots::geometry::to_parry_pose(p),
                    b.shape.as_ref(),
                )
                .is_ok_and(|d| f64::from(d.distance) > CLEARANCE)
            });
            if !clear_of_bodies {
                continue;
            }
            let mut alone = body.clone();
            alone.pose = pose;
            let scene = astra_control::Scene {
                obstacles: vec![alone],
                objects: Vec::new(),
                robot_start: None,
            };
            let checker = astra_control::CollisionChecker::new(model, &scene);
            let mut data = checker.data();
            let mut prox = Vec::new();
            let clear_of_robot = checker
                .proximities(&mut data, &q, CLEARANCE, &mut prox)
                .is_ok_and(|_| {
                    prox.iter()
                        .all(|p| !matches!(p.b, astra_control::Body::Scene(_)))
                });
            if clear_of_robot {
                sim.place_object(name, &pose)?;
                return Ok(distance);
            }
        }
        Ok(0.0)
    }

    /// Notes the first time after the disturbance that the hand holds the target (`target`).
    fn observe(&mut self, obs: &Observation, target: &str) {
        if let Some(r) = &mut self.record
            && let Some(at) = r.at_s
            && r.recovered_s.is_none()
            && obs.held.as_deref() == Some(target)
        {
            r.recovered_s = Some(obs.time - at);
        }
    }
}

/// Why an episode could not run at all, or a decision could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The simulation failed (diverged, bad input).
    #[error("simulation: {0}")]
    Sim(#[from] SimError),
    /// The planner could not be built.
    #[error("planner: {0}")]
    Planner(String),
    /// [`Episode::step`] after the episode ended: why it ended.
    #[error("the episode is over: {0}")]
    Over(String),
}

/// An episode run one decision at a time: [`run_episode`] with the decision loop in the
/// caller's hands (a Gymnasium environment, a tool that steps by hand). [`Episode::step`]
/// executes a keypose exactly as [`run_episode`] does (it is [`run_episode`]'s loop body), so
/// the same keyposes give the same episode either way.
///
/// ```no_run
/// use astra_scenarios::Suite;
/// use astra_scenarios::episode::{Episode, EpisodeParams, Policy};
/// use astra_scenarios::eval::setup_task;
/// use astra_scenarios::expert::{Expert, ExpertOptions};
/// let suite = Suite::builtin("eval")?;
/// let (split, task) = suite.resolve(None, Some("seen_2_4"), 0)?;
/// let (setup, interior) = setup_task(&suite, split, task, 0)?;
/// let model = astra_robots::panda();
/// let mut expert = Expert::new(suite.catalogue.clone(), ExpertOptions::default());
/// let mut episode = Episode::new(&model, setup, interior, &EpisodeParams::of(&suite))?;
/// expert.reset(&episode.setup().prompt, episode.observation());
/// while !episode.is_over() {
///     let keypose = expert.act(episode.steps(), episode.observation())?;
///     episode.step(keypose, None, &mut |_| {})?;
/// }
/// assert!(episode.succeeded());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Episode<'a> {
    model: &'a RobotModel,
    setup: EpisodeSetup,
    interior: Interior,
    params: EpisodeParams,
    sim: Sim,
    /// The TCP link.
    tcp: astra_robots::LinkId,
    hand: Hand,
    /// The episode's planner, reset to the scene as it is at each plan ([`plan_keypose`]).
    planner: Planner,
    container_pose: IsometryMatrix3<f64>,
    disturber: Disturber,
    steps: Vec<StepRecord>,
    observation: Observation,
    grasp_attempts: usize,
    planning_failures: usize,
    /// Whether the last gripper command carried out was a close.
    closed: bool,
    /// Whether the hand ever closed.
    ever_closed: bool,
    succeeded: bool,
    wall: Instant,
}

impl<'a> Episode<'a> {
    /// The episode `setup` of `model` in its start state, the target to be placed in a
    /// container of `interior`, bounded by `params`.
    pub fn new(
        model: &'a RobotModel,
        setup: EpisodeSetup,
        interior: Interior,
        params: &EpisodeParams,
    ) -> Result<Self, EpisodeError> {
        let wall = Instant::now();
        let sim = Sim::new(model, &setup.scene, &setup.start, &params.sim)?;
        let tcp = model
            .tcp()
            .ok_or_else(|| EpisodeError::Planner("the model has no TCP".into()))?;
        let container_pose = setup
            .scene
            .body(&setup.container)
            .map(|b| b.pose)
            .unwrap_or_else(IsometryMatrix3::identity);
        let hand = Hand::new(model)?;
        let planner = Planner::new(
            model,
            &setup.scene,
            PlanOptions {
                limit_scale: FREE_SPEED,
                ..PlanOptions::default()
            },
        )
        .map_err(|e| EpisodeError::Planner(e.to_string()))?;
        let observation = observe(tcp, &setup, &sim);
        let disturber = Disturber::new(&setup);
        let mut episode = Self {
            model,
            setup,
            interior,
            params: params.clone(),
            sim,
            tcp,
            hand,
            planner,
            container_pose,
            disturber,
            steps: Vec::new(),
            observation,
            grasp_attempts: 0,
            planning_failures: 0,
            closed: false,
            ever_closed: false,
            succeeded: false,
            wall,
        };
        episode.succeeded = episode.success();
        Ok(episode)
    }

    /// What the episode is (task, prompt, scene, labels).
    pub fn setup(&self) -> &EpisodeSetup {
        &self.setup
    }

    /// What a policy sees now.
    pub fn observation(&self) -> &Observation {
        &self.observation
    }

    /// Every decision so far.
    pub fn steps(&self) -> &[StepRecord] {
        &self.steps
    }

    /// The simulator (to render it, or read what the observation leaves out).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Whether the target rests in the container (the episode's success).
    pub fn succeeded(&self) -> bool {
        self.succeeded
    }

    /// Why no further decision may be taken without success: the decision budget or the
    /// time limit spent. `None` while one may (or after success).
    pub fn limit(&self) -> Option<String> {
        if self.succeeded {
            None
        } else if self.steps.len() >= self.params.max_decision_steps {
            Some(format!(
                "no success after {} decisions",
                self.params.max_decision_steps
            ))
        } else if self.sim.time() >= self.params.time_limit_s {
            Some(format!("time limit of {} s", self.params.time_limit_s))
        } else {
            None
        }
    }

    /// Whether the episode has ended: success, or a [`Episode::limit`] reached.
    pub fn is_over(&self) -> bool {
        self.succeeded || self.limit().is_some()
    }

    /// Grasps tried so far (`Close` commands carried out with the hand open before).
    pub fn grasp_attempts(&self) -> usize {
        self.grasp_attempts
    }

    /// Executes one decision: plans and runs `action` (see the module's overview), then
    /// observes; `label` is the expert's label of the decision, stored in its record.
    /// `on_step` is called after every simulation step. The decision's record.
    /// [`EpisodeError::Over`] once [`Episode::is_over`].
    pub fn step(
        &mut self,
        action: Keypose,
        label: Option<Label>,
        on_step: &mut dyn FnMut(&mut Sim),
    ) -> Result<&StepRecord, EpisodeError> {
        if self.succeeded {
            return Err(EpisodeError::Over("it succeeded".into()));
        }
        if let Some(why) = self.limit() {
            return Err(EpisodeError::Over(why));
        }
        let Self {
            model,
            setup,
            params,
            sim,
            hand,
            planner,
            disturber,
            steps,
            ..
        } = self;
        let world = (*model, &*hand, &*setup);
        if action.gripper == Gripper::Close && !self.ever_closed {
            // A disturbance of the approach comes before the hand first closes.
            disturber.step(world, sim, true)?;
        }
        // A decision that keeps the goal of the motion just interrupted (its TCP position
        // within `redecide_m` of it): the policy saw the object move and kept its goal, so
        // that object does not cut this motion short
        // again (a ball rolling on at a centimetre a second would otherwise spend every
        // decision on the same approach).
        let watch = !steps.last().is_some_and(|s| {
            matches!(s.outcome, Outcome::Interrupted(_))
                && same_place(&s.action, &action, params.redecide_m)
        });
        // Every step: the disturbance when it is due, then the caller's hook.
        let mut hook = |sim: &mut Sim| {
            if let Err(e) = disturber.step(world, sim, false) {
                disturber.error.get_or_insert(e);
            }
            on_step(sim);
        };
        let mut raised_m = None;
        let outcome = execute(
            model,
            hand,
            setup,
            planner,
            sim,
            &action,
            params,
            watch,
            &mut raised_m,
            &mut hook,
        )?;
        if let Some(e) = self.disturber.error.take() {
            return Err(e.into());
        }
        if matches!(outcome, Outcome::PlanningFailed(_)) {
            self.planning_failures += 1;
        }
        if outcome == Outcome::Reached {
            if action.gripper == Gripper::Close && !self.closed {
                self.grasp_attempts += 1;
            }
            self.closed = action.gripper == Gripper::Close;
            self.ever_closed |= self.closed;
        }
        let observation = observe(self.tcp, &self.setup, &self.sim);
        self.steps.push(StepRecord {
            observation: std::mem::replace(&mut self.observation, observation),
            action,
            outcome,
            actor: label.as_ref().map(|l| l.actor),
            label: label.map(|l| l.keypose),
            raised_m,
        });
        self.disturber
            .observe(&self.observation, &self.setup.target);
        self.succeeded = self.success();
        let last = self.steps.len() - 1;
        Ok(&self.steps[last])
    }

    /// Success: the target inside the container, at rest, touched by no finger.
    fn success(&self) -> bool {
        let Some((x, v)) = self.sim.object_state(&self.setup.target) else {
            return false;
        };
        let p = self
            .container_pose
            .inverse_transform_point(&Point3::from(x.translation.vector));
        self.interior.contains(&p, IN_CONTAINER_M)
            && v.norm() < AT_REST_M_S
            && !self.hand.touches(&self.sim, &self.setup.target)
    }

    /// The episode's record so far; `failure` says why it ended without success (kept only
    /// then; [`Episode::limit`] when `None` and a limit was reached).
    pub fn record(&self, failure: Option<String>) -> EpisodeRecord {
        let failure = if self.succeeded {
            None
        } else {
            failure.or_else(|| self.limit())
        };
        EpisodeRecord {
            task: self.setup.task.name.clone(),
            split: self.setup.split.clone(),
            seed: self.setup.seed,
            prompt: self.setup.prompt.clone(),
            target: self.setup.target.clone(),
            container: self.setup.container.clone(),
            success: self.succeeded,
            decision_steps: self.steps.len(),
            grasp_attempts: self.grasp_attempts,
            regrasps: self.grasp_attempts.saturating_sub(1),
            planning_failures: self.planning_failures,
            sim_time_s: self.sim.time(),
            wall_time_s: self.wall.elapsed().as_secs_f64(),
            failure,
            steps: self.steps.clone(),
            final_observation: self.observation.clone(),
            disturbance: self.disturber.record.clone(),
            decision_times_s: Vec::new(),
        }
    }
}

/// What a policy sees of the episode `setup` in `sim` (`tcp`: the model's TCP link).
fn observe(tcp: astra_robots::LinkId, setup: &EpisodeSetup, sim: &Sim) -> Observation {
    let mut objects = Vec::new();
    for l in &setup.labels {
        let (pose, velocity) = if l.is_container {
            let b = setup
                .scene
                .body(&l.name)
                .map(|b| b.pose)
                .unwrap_or_else(IsometryMatrix3::identity);
            (b, Vector3::zeros())
        } else {
            match sim.object_state(&l.name) {
                Some(s) => s,
                None => continue,
            }
        };
        objects.push(ObjectObservation::of(l, pose, velocity));
    }
    let status = sim.gripper_status();
    Observation {
        time: sim.time(),
        q: sim.joint_positions(),
        tcp: sim.link_pose(tcp).unwrap_or_else(IsometryMatrix3::identity),
        gripper_width: status.map_or(0.0, |s| s.width),
        grasped: status.is_some_and(|s| s.is_grasped),
        held: sim
            .object_names()
            .into_iter()
            .find(|n| sim.object_held(n))
            .map(str::to_string),
        objects,
    }
}

/// Runs the episode `setup` with `policy` under `params`; `on_step` is called after every
/// simulation step (e.g. to render frames). The loop over [`Episode::step`].
pub fn run_episode(
    model: &RobotModel,
    setup: &EpisodeSetup,
    interior: Interior,
    policy: &mut dyn Policy,
    params: &EpisodeParams,
    on_step: &mut dyn FnMut(&mut Sim),
) -> Result<EpisodeRecord, EpisodeError> {
    let mut episode = Episode::new(model, setup.clone(), interior, params)?;
    policy.reset(&setup.prompt, episode.observation());
    let mut failure = None;
    let mut times = Vec::new();
    while !episode.is_over() {
        let started = std::time::Instant::now();
        let decided = policy.act(episode.steps(), episode.observation());
        let action = match decided {
            Ok(a) => {
                // One time per decision taken (a policy that gave up took none).
                times.push(started.elapsed().as_secs_f64());
                a
            }
            Err(e) => {
                failure = Some(format!("the policy gave up: {e}"));
                break;
            }
        };
        let label = policy.take_label();
        let record = episode.step(action, label, on_step)?;
        // A goal the executor raised: the policy's history holds where the hand went.
        if let Some(k) = record.executed()
            && let Err(e) = policy.executed_instead(&k)
        {
            failure = Some(format!("the policy gave up: {e}"));
            break;
        }
    }
    let mut record = episode.record(failure);
    record.decision_times_s = times;
    Ok(record)
}

/// The measured configuration, clamped to the position limits (a joint pressed against its
/// limit reads a hair beyond it, which the planner would reject).
fn measured_q(model: &RobotModel, sim: &Sim) -> Vec<f64> {
    let (lo, hi) = model.position_limits();
    sim.joint_positions()
        .iter()
        .enumerate()
        .map(|(d, q)| q.clamp(lo[d], hi[d]))
        .collect()
}

/// The hand's fingers, looked up once per episode.
struct Hand {
    /// The hand link (the sidecar's `[gripper] hand`).
    link: astra_robots::LinkId,
    /// Its fingers (`[gripper] fingers`).
    fingers: Vec<astra_robots::LinkId>,
}

impl Hand {
    /// The robot's hand from its sidecar; an episode needs one.
    fn new(model: &RobotModel) -> Result<Self, EpisodeError> {
        let link = model.hand().ok_or_else(|| {
            EpisodeError::Planner(format!(
                "{}: the robot's sidecar names no [gripper] hand and fingers",
                model.source()
            ))
        })?;
        Ok(Self {
            link,
            fingers: model.fingers().to_vec(),
        })
    }

    /// Whether object `name` touches both fingers (in the hand, lifted or not).
    fn holds(&self, sim: &Sim, name: &str) -> bool {
        !self.fingers.is_empty()
            && self
                .fingers
                .iter()
                .all(|f| sim.object_touches_link(name, *f))
    }

    /// Whether object `name` touches either finger.
    fn touches(&self, sim: &Sim, name: &str) -> bool {
        self.fingers
            .iter()
            .any(|f| sim.object_touches_link(name, *f))
    }

    /// The object in the hand, if any: one touching both fingers of a hand that reports a
    /// grasp or is not wide open. An open hand around an object (at a grasp, before the
    /// close) holds nothing: planning as if it did attaches the object resting on the table to
    /// the hand, and no pose is free.
    fn in_hand(&self, sim: &Sim) -> Option<String> {
        if sim
            .gripper_status()
            .is_some_and(|s| !s.is_grasped && s.width >= s.max_width - OPEN_SLACK)
        {
            return None;
        }
        sim.object_names()
            .into_iter()
            .find(|n| self.holds(sim, n))
            .map(str::to_string)
    }
}

/// The name of the robot's hand link (the sidecar's `[gripper] hand`; [`run_episode`] refuses a
/// robot without one, and an empty name is an unknown link for the checker).
fn hand_name(model: &RobotModel) -> &str {
    model.hand().map_or("", |h| model.link(h).name.as_str())
}

/// Resets the episode's planner to `scene` at `options`' limit scale, with the object in the
/// hand, when it is in the scene, attached.
fn prepare(
    planner: &mut Planner,
    model: &RobotModel,
    scene: &astra_control::Scene,
    options: &PlanOptions,
    held: Option<&str>,
    q: &[f64],
) -> Result<(), astra_control::planner::PlanError> {
    planner.reset(scene, options.limit_scale)?;
    if let Some(h) = held.filter(|h| scene.body(h).is_some()) {
        planner.checker_mut().attach(h, hand_name(model), q)?;
    }
    Ok(())
}

/// How many times [`execute`] lifts the hand [`ESCAPE_STEP_M`] out of a contact that makes
/// the start of a plan collide before it gives the keypose up as a planning failure.
const ESCAPES: usize = 4;

/// How far each escape lifts the hand (m).
const ESCAPE_STEP_M: f64 = 0.03;

/// An object touching the hand that rose this much (m) during an escape moved with the hand:
/// it is carried.
const CARRIED_RISE_M: f64 = 0.02;

/// The height of an object's centre in the simulator.
fn object_z(sim: &Sim, name: &str) -> Option<f64> {
    sim.object_state(name).map(|(x, _)| x.translation.vector.z)
}

/// Moves the TCP straight up by [`ESCAPE_STEP_M`] out of a contact the planner rejects as a
/// start in collision (the table under a grasped object, the object under the fingers), through
/// the executor checking the static scene less the bodies the robot touches now, the object in the hand (or `carried`) attached. `false` when
/// no such motion exists.
fn escape_up(
    model: &RobotModel,
    hand: &Hand,
    setup: &EpisodeSetup,
    sim: &mut Sim,
    carried: Option<&str>,
    on_step: &mut dyn FnMut(&mut Sim),
) -> Result<bool, EpisodeError> {
    let q = measured_q(model, sim);
    let Some(tcp) = model.tcp() else {
        return Ok(false);
    };
    let Some(mut goal) = sim.link_pose(tcp) else {
        return Ok(false);
    };
    goal.translation.vector.z += ESCAPE_STEP_M;
    let Ok(mut ik) = astra_control::PoseIk::new(model, &model.link(tcp).name) else {
        return Ok(false);
    };
    let Ok(sol) = ik.solve(&goal, &q, &astra_control::IkOptions::default(), None) else {
        return Ok(false);
    };
    // IK moves only the TCP's chain: the fingers keep their seed values.
    let target = sol.q.clone();
    let Ok(mut generator) =
        astra_control::trajectory::TrajectoryGenerator::new(model, ESCAPE_SPEED)
    else {
        return Ok(false);
    };
    let Ok(traj) = generator.line(&q, &target) else {
        return Ok(false);
    };
    let held = hand.in_hand(sim).or_else(|| carried.map(str::to_string));
    let checker = safety_checker(model, &setup.scene, held.as_deref(), sim)?;
    let targets = [JointState::at_rest(&target)];
    let motion = Motion {
        targets: &targets,
        duration: traj.duration(),
        checker,
        scale: ESCAPE_SPEED,
        watched: None,
    };
    let ended = run_motion(model, sim, &motion, None, hand, f64::INFINITY, on_step)?;
    Ok(ended.is_none())
}

/// Whether any joint moves faster than 0.01 rad/s.
fn is_moving(sim: &Sim) -> bool {
    sim.joint_velocities().iter().any(|v| v.abs() > 0.01)
}

/// Brakes the arm to rest through the controller, where it is.
fn brake(
    model: &RobotModel,
    hand: &Hand,
    setup: &EpisodeSetup,
    sim: &mut Sim,
    time_limit_s: f64,
    on_step: &mut dyn FnMut(&mut Sim),
) -> Result<Option<Outcome>, EpisodeError> {
    use crate::executor::{ExecError, Executor, ExecutorOptions, MotionEnd};
    let held = hand.in_hand(sim);
    let checker = safety_checker(model, &setup.scene, held.as_deref(), sim)?;
    let mut exec = Executor::new(model, checker, ExecutorOptions::default())
        .map_err(|e| EpisodeError::Planner(e.to_string()))?;
    exec.stop();
    match exec.run(sim, time_limit_s, &mut |sim| {
        on_step(sim);
        false
    }) {
        Ok(r) if r.end == MotionEnd::TimedOut => Ok(Some(Outcome::TimedOut)),
        Ok(_) => Ok(None),
        Err(ExecError::Sim(e)) => Err(e.into()),
        Err(e) => Ok(Some(Outcome::Stopped(e.to_string()))),
    }
}

/// The limit scale of [`escape_up`].
const ESCAPE_SPEED: f64 = 0.3;

/// What the executor checks a motion planned in `scene` against: the
/// robot itself and the scene's static bodies, less those the robot (or its load) touches
/// now (what a lift starts from), with `held` attached where it is now. Movable objects are
/// left out: the planner keeps clear of them, and touching one is manipulation.
fn safety_checker(
    model: &RobotModel,
    scene: &astra_control::Scene,
    held: Option<&str>,
    sim: &Sim,
) -> Result<astra_control::CollisionChecker, EpisodeError> {
    let q = measured_q(model, sim);
    let planner_error = |e: astra_control::CollisionError| EpisodeError::Planner(e.to_string());
    let mut fixed = scene.clone();
    fixed.objects.retain(|o| Some(o.name.as_str()) == held);
    if let Some(h) = held
        && let Some((pose, _)) = sim.object_state(h)
        && let Some(b) = fixed.objects.iter_mut().find(|o| o.name == h)
    {
        b.pose = pose;
    }
    let build = |scene: &astra_control::Scene| {
        let mut c = astra_control::CollisionChecker::new(model, scene);
        if let Some(h) = held.filter(|h| scene.body(h).is_some()) {
            c.attach(h, hand_name(model), &q).map_err(planner_error)?;
        }
        Ok::<_, EpisodeError>(c)
    };
    let checker = build(&fixed)?;
    let mut data = checker.data();
    let mut prox = Vec::new();
    checker
        .proximities(&mut data, &q, 0.0, &mut prox)
        .map_err(planner_error)?;
    let touching: Vec<String> = prox
        .iter()
        .filter(|p| p.distance <= 0.0)
        .flat_map(|p| [p.a, p.b])
        .filter(|b| matches!(b, astra_control::Body::Scene(_)))
        .map(|b| checker.body_name(b).to_string())
        .collect();
    if touching.is_empty() {
        return Ok(checker);
    }
    fixed.obstacles.retain(|o| !touching.contains(&o.name));
    build(&fixed)
}

/// Whether two keyposes put the TCP within `within` (m) of each other, whatever their
/// orientations and gripper commands: the same goal for an object that moved by more than
/// that (a policy's yaw for a ball, or its bins one step apart, may differ).
fn same_place(a: &Keypose, b: &Keypose, within: f64) -> bool {
    (a.pose.translation.vector - b.pose.translation.vector).norm() < within
}

/// Plans and executes one keypose, then runs the gripper; with `watch` a move of the object it goes for cuts the motion short.
#[allow(clippy::too_many_arguments)]
fn execute(
    model: &RobotModel,
    hand: &Hand,
    setup: &EpisodeSetup,
    planner: &mut Planner,
    sim: &mut Sim,
    action: &Keypose,
    params: &EpisodeParams,
    watch: bool,
    raised_m: &mut Option<f64>,
    on_step: &mut dyn FnMut(&mut Sim),
) -> Result<Outcome, EpisodeError> {
    let time_limit_s = params.time_limit_s;
    let raise = params.raise_grasps;
    let mut carried: Option<String> = None;
    let mut plan = plan_keypose(model, hand, setup, planner, sim, action, None, raise);
    if plan.is_err() && is_moving(sim) {
        // A decision that interrupted a motion, and no motion from where the arm is: brake to
        // rest, then plan from there.
        if let Some(o) = brake(model, hand, setup, sim, time_limit_s, on_step)? {
            return Ok(o);
        }
        plan = plan_keypose(model, hand, setup, planner, sim, action, None, raise);
    }
    // In contact with what the hand holds or was about to grasp: lift off ESCAPE_STEP_M at a
    // time (up to ESCAPES times: fingers closed deep in a large object, a tipped load under
    // the hand), then plan. An object the hand touches that rose with it is carried, held by
    // the fingers or not: it is planned as attached.
    for _ in 0..ESCAPES {
        let Err(astra_control::planner::PlanError::StartInCollision { a, b }) = &plan else {
            break;
        };
        let touched: Option<(String, f64)> = [a, b]
            .into_iter()
            .find_map(|n| object_z(sim, n).map(|z| (n.clone(), z)));
        if !escape_up(model, hand, setup, sim, carried.as_deref(), on_step)? {
            break;
        }
        if let Some((name, z)) = touched {
            let rose = object_z(sim, &name).is_some_and(|now| now - z >= CARRIED_RISE_M);
            if rose && hand.in_hand(sim).is_none() {
                carried = Some(name);
            }
        }
        plan = plan_keypose(
            model,
            hand,
            setup,
            planner,
            sim,
            action,
            carried.as_deref(),
            raise,
        );
    }
    let planned = match plan {
        Ok(p) => p,
        Err(e) => return Ok(Outcome::PlanningFailed(e.to_string())),
    };
    *raised_m = planned.raised_m;
    let held = hand.in_hand(sim);
    let ended = {
        let checker = safety_checker(model, &planned.scene, planned.held.as_deref(), sim)?;
        // The object the motion goes for, while the hand holds nothing.
        // An object a finger touches as the motion starts moves with the hand (jammed
        // between the fingers without a hold, or pressed by one after a miss): its moving
        // is the motion's doing, not a change of the world to decide on.
        let watched = if held.is_none() && carried.is_none() && watch {
            watched_object(setup, sim, &action.pose)
                .filter(|(name, _)| !hand.touches(sim, name))
                .map(|(name, at)| Watched {
                    name,
                    at,
                    by: params.redecide_m,
                })
        } else {
            None
        };
        let motion = Motion {
            targets: &planned.plan.targets,
            duration: planned.plan.trajectory.duration(),
            checker,
            scale: planned.scale,
            watched,
        };
        run_motion(
            model,
            sim,
            &motion,
            held.as_deref(),
            hand,
            time_limit_s,
            on_step,
        )?
    };
    if let Some(o) = ended {
        return Ok(o);
    }
    // The gripper.
    match action.gripper {
        Gripper::Close => {
            sim.gripper_grasp(0.0, FINGER_SPEED, GRASP_FORCE, 0.0, OPEN_WIDTH_M)?;
            settle_gripper(sim, time_limit_s, on_step)?;
        }
        Gripper::Open => {
            sim.gripper_move(OPEN_WIDTH_M, FINGER_SPEED)?;
            settle_gripper(sim, time_limit_s, on_step)?;
        }
    }
    Ok(Outcome::Reached)
}

/// A plan and what it was planned in.
struct Planned {
    plan: astra_control::planner::Plan,
    /// The scene it was planned in (bodies a grasp touches or a retreat lifts off left out).
    scene: astra_control::Scene,
    /// The object attached to the hand for it.
    held: Option<String>,
    /// Its limit scale.
    scale: f64,
    /// How far its goal was moved back along the approach axis ([`raise_grasp`]).
    raised_m: Option<f64>,
}

/// A plan to the keypose in the scene as it is now, with the object in the hand (or
/// `carried`, one that moves with the hand without the fingers holding it) attached.
#[allow(clippy::too_many_arguments)]
fn plan_keypose(
    model: &RobotModel,
    hand: &Hand,
    setup: &EpisodeSetup,
    planner: &mut Planner,
    sim: &Sim,
    action: &Keypose,
    carried: Option<&str>,
    raise: bool,
) -> Result<Planned, astra_control::planner::PlanError> {
    use astra_control::planner::PlanError;
    let q = measured_q(model, sim);
    let held = hand.in_hand(sim).or_else(|| carried.map(str::to_string));
    // The scene as it is now.
    let mut scene = setup.scene.clone();
    for b in &mut scene.objects {
        if let Some((x, _)) = sim.object_state(&b.name) {
            b.pose = x;
        }
    }
    // Slower with something in the hand, so it stays there.
    let options = PlanOptions {
        limit_scale: if held.is_some() {
            CARRY_SPEED
        } else {
            FREE_SPEED
        },
        ..PlanOptions::default()
    };
    prepare(planner, model, &scene, &options, held.as_deref(), &q)?;
    let start = JointState::at_rest(&q);
    let tcp = sim.link_pose(
        model
            .tcp()
            .ok_or_else(|| PlanError::Invalid("the model has no TCP".into()))?,
    );
    let scale = options.limit_scale;
    let planned = |plan, scene: astra_control::Scene, held: Option<String>| Planned {
        plan,
        scene,
        held,
        scale,
        raised_m: None,
    };
    match plan_with(planner, &start, tcp.as_ref(), &action.pose) {
        Ok(p) => Ok(planned(p, scene, held)),
        Err(PlanError::StartInCollision { a, b }) if is_retreat(tcp.as_ref(), &action.pose) => {
            // Lifting off what the hand or its load rests on (the table under a grasped
            // object): a straight retreat along the tool axis cannot drive further into it,
            // so leave that body out for this line only.
            let names: Vec<&String> = [&a, &b]
                .into_iter()
                .filter(|n| Some(n.as_str()) != held.as_deref() && scene.body(n).is_some())
                .collect();
            if names.is_empty() {
                return Err(PlanError::StartInCollision { a, b });
            }
            scene.obstacles.retain(|o| !names.contains(&&o.name));
            scene.objects.retain(|o| !names.contains(&&o.name));
            prepare(planner, model, &scene, &options, held.as_deref(), &q)?;
            let along = tool_line(tcp.as_ref(), &action.pose).unwrap_or(0.0);
            let p = planner.cartesian(&start.q, along)?;
            Ok(planned(p, scene, held))
        }
        Err(first) => {
            // A goal that touches objects (a grasp): leave the objects the hand would touch
            // there out and plan again.
            if matches!(first, PlanError::StartInCollision { .. }) {
                return Err(first);
            }
            // With the hand empty, a goal at which more than the fingers would reach the
            // objects (the palm on the top of a tall one: a grasp too low) is moved back
            // along its approach axis until only the fingers do.
            let raised = if raise && held.is_none() {
                watched_object(setup, sim, &action.pose).and_then(|(target, _)| {
                    raise_grasp(model, hand, planner.checker(), &target, action, &q)
                })
            } else {
                None
            };
            if let Some((goal, m)) = raised {
                let k = Keypose {
                    pose: goal,
                    gripper: action.gripper,
                };
                let touching = touched_at_goal(model, planner.checker(), &scene, &k, &q);
                let mut raised_scene = scene.clone();
                raised_scene.objects.retain(|b| !touching.contains(&b.name));
                prepare(planner, model, &raised_scene, &options, held.as_deref(), &q)?;
                if let Ok(p) = plan_with(planner, &start, tcp.as_ref(), &goal) {
                    return Ok(Planned {
                        raised_m: Some(m),
                        ..planned(p, raised_scene, held)
                    });
                }
                // No plan to the raised goal: the goal as asked, as without raising.
                prepare(planner, model, &scene, &options, held.as_deref(), &q)?;
            }
            let touching = touched_at_goal(model, planner.checker(), &scene, action, &q);
            if touching.is_empty() {
                return Err(first);
            }
            scene.objects.retain(|b| !touching.contains(&b.name));
            prepare(planner, model, &scene, &options, held.as_deref(), &q)?;
            let p = plan_with(planner, &start, tcp.as_ref(), &action.pose)?;
            Ok(planned(p, scene, held))
        }
    }
}

/// Whether `goal` is straight back along the TCP's axis (up, for a hand pointing down) with
/// the same orientation.
fn is_retreat(tcp: Option<&IsometryMatrix3<f64>>, goal: &IsometryMatrix3<f64>) -> bool {
    tool_line(tcp, goal).is_some_and(|along| along < 0.0)
}

/// The signed distance along the TCP's axis to `goal` when the goal lies on that axis with
/// the same orientation.
fn tool_line(tcp: Option<&IsometryMatrix3<f64>>, goal: &IsometryMatrix3<f64>) -> Option<f64> {
    let x = tcp?;
    let axis = x.rotation.matrix().column(2).into_owned();
    let d = goal.translation.vector - x.translation.vector;
    let along = d.dot(&axis);
    let lateral = (d - axis * along).norm();
    (x.rotation.angle_to(&goal.rotation) < LINE_ANGLE_RAD
        && lateral < LINE_LATERAL_M
        && along.abs() > LINE_MIN_M)
        .then_some(along)
}

/// A goal on the TCP's axis: its orientation within this of the TCP's (rad) ...
const LINE_ANGLE_RAD: f64 = 0.02;
/// ... its position within this of the axis (m) ...
const LINE_LATERAL_M: f64 = 0.005;
/// ... and at least this far along it (m; nearer is no motion).
const LINE_MIN_M: f64 = 0.002;

/// A straight tool-axis line when the goal lies on the TCP's own axis with the same
/// orientation (approaches, lifts, lowering: a joint-space motion between such poses tilts
/// the hand on the way, which swings a long grasped object into the table); otherwise, or
/// when the line cannot be followed, a planned motion to the pose.
fn plan_with(
    planner: &mut Planner,
    start: &JointState,
    tcp: Option<&IsometryMatrix3<f64>>,
    goal: &IsometryMatrix3<f64>,
) -> Result<astra_control::planner::Plan, astra_control::planner::PlanError> {
    if let Some(Ok(p)) = tool_line(tcp, goal).map(|along| planner.cartesian(&start.q, along)) {
        return Ok(p);
    }
    planner.plan_to_pose(start, goal)
}

/// A planned motion for the executor: the states it passes through
/// ([`astra_control::planner::Plan::targets`]), its planned duration, what it is checked
/// against ([`safety_checker`]) and the limit scale it was planned with.
struct Motion<'a> {
    targets: &'a [JointState],
    duration: f64,
    checker: astra_control::CollisionChecker,
    scale: f64,
    /// The object it goes for, watched for a move ([`EpisodeParams::redecide_m`]).
    watched: Option<Watched>,
}

/// An object a motion goes for: its name, where it was when the motion started, and how far
/// it may move before the motion is interrupted (m).
struct Watched {
    name: String,
    at: Vector3<f64>,
    by: f64,
}

/// The object nearest the goal horizontally (within [`WATCH_RADIUS_M`]) and where it is now;
/// not the container, nor anything over its footprint (a target just released into it, which
/// settles while the hand retreats).
fn watched_object(
    setup: &EpisodeSetup,
    sim: &Sim,
    goal: &IsometryMatrix3<f64>,
) -> Option<(String, Vector3<f64>)> {
    let g = goal.translation.vector.xy();
    let footprint = setup.scene.body(&setup.container).map(|b| {
        b.shape
            .compute_aabb(&astra_robots::geometry::to_parry_pose(&b.pose))
    });
    let over_container = |p: &Vector3<f64>| {
        footprint.is_some_and(|a| {
            (a.mins.x as f64..=a.maxs.x as f64).contains(&p.x)
                && (a.mins.y as f64..=a.maxs.y as f64).contains(&p.y)
        })
    };
    setup
        .labels
        .iter()
        .filter(|l| !l.is_container)
        .filter_map(|l| {
            let (x, _) = sim.object_state(&l.name)?;
            let at = x.translation.vector;
            if over_container(&at) {
                return None;
            }
            let d = (at.xy() - g).norm();
            (d <= WATCH_RADIUS_M).then(|| (d, l.name.clone(), at))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, name, at)| (name, at))
}

/// Runs a planned motion through the executor ([`crate::executor`]: the Controller in the
/// loop); with `held`, brakes the arm to rest and returns [`Outcome::Preempted`] when that
/// object has left the hand for 30 ms. `None` when the goal was reached, or as near as the
/// arm got when it was held back past its plan by what it presses on.
fn run_motion(
    model: &RobotModel,
    sim: &mut Sim,
    motion: &Motion,
    held: Option<&str>,
    hand: &Hand,
    time_limit_s: f64,
    on_step: &mut dyn FnMut(&mut Sim),
) -> Result<Option<Outcome>, EpisodeError> {
    use crate::executor::{ExecError, Executor, ExecutorOptions, MotionEnd};
    let mut exec = Executor::new(
        model,
        motion.checker.clone(),
        ExecutorOptions {
            limit_scale: motion.scale,
            ..ExecutorOptions::default()
        },
    )
    .map_err(|e| EpisodeError::Planner(e.to_string()))?;
    if let Err(e) = exec.follow_targets(motion.targets, motion.duration) {
        // A target the controller refuses (it checks what the planner checked): nothing was
        // commanded.
        return Ok(Some(Outcome::Stopped(e.to_string())));
    }
    let mut lost = 0;
    let lost_steps = steps(sim, LOST_FOR_S);
    let moved: std::cell::Cell<Option<f64>> = std::cell::Cell::new(None);
    // Once a finger touches the watched object, its moving is the hand's doing (a descent
    // landing on its edge pushes it): not a change of the world to decide on; it is no longer
    // watched for the rest of the motion.
    let touched = std::cell::Cell::new(false);
    let mut run = |exec: &mut Executor, sim: &mut Sim, watch: bool| {
        exec.run(sim, time_limit_s, &mut |sim| {
            on_step(sim);
            if !watch {
                return false;
            }
            if let Some(w) = &motion.watched
                && !touched.get()
                && hand.touches(sim, &w.name)
            {
                touched.set(true);
            }
            if let Some(w) = &motion.watched
                && !touched.get()
                && let Some((x, _)) = sim.object_state(&w.name)
            {
                let d = (x.translation.vector - w.at).norm();
                if d > w.by {
                    moved.set(Some(d));
                    return true;
                }
            }
            match held {
                Some(h) => {
                    lost = if hand.holds(sim, h) { 0 } else { lost + 1 };
                    lost >= lost_steps
                }
                None => false,
            }
        })
    };
    let end = match run(&mut exec, sim, true) {
        Ok(r) => r.end,
        Err(ExecError::Sim(e)) => return Err(e.into()),
        Err(e) => return Ok(Some(Outcome::Stopped(e.to_string()))),
    };
    Ok(match end {
        MotionEnd::Reached | MotionEnd::Blocked => None,
        MotionEnd::TimedOut => Some(Outcome::TimedOut),
        MotionEnd::Stopped(reason) => Some(Outcome::Stopped(reason.to_string())),
        MotionEnd::Interrupted => {
            if let (Some(d), Some(w)) = (moved.get(), &motion.watched) {
                // The object it went for moved: the policy decides again at once, the arm
                // still moving; the next motion starts from this state ([`execute`]).
                return Ok(Some(Outcome::Interrupted(format!(
                    "`{}` moved {:.1} cm",
                    w.name,
                    d * 100.0
                ))));
            }
            // The object left the hand: brake to rest where the arm is.
            exec.stop();
            match run(&mut exec, sim, false) {
                Ok(_) => {}
                Err(ExecError::Sim(e)) => return Err(e.into()),
                Err(e) => return Ok(Some(Outcome::Stopped(e.to_string()))),
            }
            Some(Outcome::Preempted)
        }
    })
}

/// Steps until the fingers stop (width steady to [`GRIPPER_STEADY_M`] over
/// [`GRIPPER_WINDOW_S`], at least [`GRIPPER_MIN_S`]), at most [`GRIPPER_MAX_S`], holding the
/// arm's command; then [`OBJECTS_SETTLE_S`] more.
fn settle_gripper(
    sim: &mut Sim,
    time_limit_s: f64,
    on_step: &mut dyn FnMut(&mut Sim),
) -> Result<(), SimError> {
    let (most, least, window) = (
        steps(sim, GRIPPER_MAX_S),
        steps(sim, GRIPPER_MIN_S),
        steps(sim, GRIPPER_WINDOW_S),
    );
    let mut widths = Vec::with_capacity(most);
    for k in 0..most {
        if sim.time() >= time_limit_s {
            break;
        }
        sim.step()?;
        on_step(sim);
        widths.push(sim.gripper_status().map_or(0.0, |s| s.width));
        if k >= least && (widths[k] - widths[k - window]).abs() < GRIPPER_STEADY_M {
            break;
        }
    }
    for _ in 0..steps(sim, OBJECTS_SETTLE_S) {
        sim.step()?;
        on_step(sim);
    }
    Ok(())
}

/// How far back along its approach axis [`raise_grasp`] moves a goal at most (m; a grasp
/// that needs more is planned as asked) ...
const RAISE_MAX_M: f64 = 0.08;
/// ... in steps of this (m).
const RAISE_STEP_M: f64 = 0.0025;

/// Whether the robot at `q` touches scene body `target` (by `checker`, its margin included)
/// with a link that is not one of the fingers; `None` when the query fails.
fn palm_touches(
    hand: &Hand,
    checker: &astra_control::CollisionChecker,
    data: &mut astra_control::CollisionData,
    target: &str,
    q: &[f64],
    prox: &mut Vec<astra_control::Proximity>,
) -> Option<bool> {
    checker.proximities(data, q, 0.0, prox).ok()?;
    Some(prox.iter().any(|p| {
        p.distance <= 0.0
            && matches!(p.a, astra_control::Body::Link(l) if !hand.fingers.contains(&l))
            && matches!(p.b, astra_control::Body::Scene(_))
            && checker.body_name(p.b) == target
    }))
}

/// A grasp goal at which the empty hand reaches `target` (the object it goes for: the one
/// nearest the goal horizontally, [`watched_object`]) with its fingers only: `action`'s pose
/// when the robot at an IK solution of it touches `target` (by `checker`, the planner's,
/// margin included) with its fingers alone or not at all (then `None`), else the pose moved
/// back along its own z axis (the approach: up, for a hand pointing down) by the least
/// multiple of [`RAISE_STEP_M`] up to [`RAISE_MAX_M`] at which it does, and that distance.
/// `None` too when no such pose is found or the goal has no IK solution: the goal is then
/// planned as asked. What a grasp too low for a tall object becomes: the fingers around its
/// top instead of the palm pressing it over. Other objects under the palm (a neighbour) do
/// not raise a grasp: lifted clear of them, the fingers would close over the target.
fn raise_grasp(
    model: &RobotModel,
    hand: &Hand,
    checker: &astra_control::CollisionChecker,
    target: &str,
    action: &Keypose,
    q: &[f64],
) -> Option<(IsometryMatrix3<f64>, f64)> {
    let tcp = model.tcp()?;
    let mut ik = astra_control::PoseIk::new(model, &model.link(tcp).name).ok()?;
    let options = astra_control::IkOptions::default();
    let mut seed = ik.solve(&action.pose, q, &options, None).ok()?.q;
    let mut data = checker.data();
    let mut prox = Vec::new();
    if !palm_touches(hand, checker, &mut data, target, &seed, &mut prox)? {
        return None;
    }
    let steps = (RAISE_MAX_M / RAISE_STEP_M).round() as usize;
    for i in 1..=steps {
        let lift = i as f64 * RAISE_STEP_M;
        let pose = action.pose * Translation3::new(0.0, 0.0, -lift);
        let Ok(sol) = ik.solve(&pose, &seed, &options, None) else {
            continue;
        };
        if !palm_touches(hand, checker, &mut data, target, &sol.q, &mut prox)? {
            return Some((pose, lift));
        }
        seed = sol.q;
    }
    None
}

/// The scene objects the robot would touch at an IK solution of the goal (for a grasp: the
/// target), by `checker` (the planner's, with the object in the hand attached, so that one is
/// not among them).
fn touched_at_goal(
    model: &RobotModel,
    checker: &astra_control::CollisionChecker,
    scene: &astra_control::Scene,
    action: &Keypose,
    q: &[f64],
) -> Vec<String> {
    let Some(tcp) = model.tcp() else {
        return Vec::new();
    };
    let Ok(mut ik) = astra_control::PoseIk::new(model, &model.link(tcp).name) else {
        return Vec::new();
    };
    let Ok(sol) = ik.solve(&action.pose, q, &astra_control::IkOptions::default(), None) else {
        return Vec::new();
    };
    let mut data = checker.data();
    let mut out = Vec::new();
    let mut prox = Vec::new();
    if checker
        .proximities(&mut data, &sol.q, 0.0, &mut prox)
        .is_ok()
    {
        for p in prox {
            // Scene bodies only: the object in the hand is attached, not one of them.
            if p.distance <= 0.0 && matches!(p.b, astra_control::Body::Scene(_)) {
                let name = checker.body_name(p.b).to_string();
                if scene.objects.iter().any(|b| b.name == name) {
                    out.push(name);
                }
            }
        }
    }
    out.sort();
    out.dedup();
    out
}
