//! Evaluation over suites: episodes per split, success rates with 95 % confidence intervals.
//!
//! Episode `i` of a split runs the split's task `i mod (number of tasks)` (so every task is
//! covered evenly) with the seed [`episode_seed`]`(seed, split, i)`; episodes run in
//! parallel (rayon) and the results come back in episode order, so the same seed gives the
//! same numbers on any number of threads. Confidence intervals are Wilson score intervals.

use rayon::prelude::*;

use crate::episode::{EpisodeError, EpisodeParams, EpisodeRecord, Policy, run_episode};
use crate::sample::{Placement, SampleError, draw};
use crate::suite::{Split, Suite};

/// An evaluation failure.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The split is not in the suite.
    #[error("the suite has no split \"{0}\"")]
    UnknownSplit(String),
    /// An episode could not be drawn.
    #[error(transparent)]
    Sample(#[from] SampleError),
    /// An episode could not run.
    #[error("{task} (seed {seed}): {source}")]
    Episode {
        /// The task.
        task: String,
        /// Its seed.
        seed: u64,
        /// What failed.
        source: EpisodeError,
    },
}

/// The seed of episode `index` of `split` under the evaluation seed `seed` (SplitMix64 of
/// their combination: well spread, stable across versions).
pub fn episode_seed(seed: u64, split: &str, index: usize) -> u64 {
    let mut h = seed ^ 0x9E37_79B9_7F4A_7C15;
    for b in split.bytes() {
        h = splitmix(h ^ b as u64);
    }
    splitmix(h ^ index as u64)
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The Wilson score interval (95 %) of `k` successes in `n` trials.
///
/// ```
/// let (lo, hi) = astra_scenarios::eval::wilson(97, 100);
/// assert!((lo - 0.9155).abs() < 1e-3 && (hi - 0.9897).abs() < 1e-3);
/// assert_eq!(astra_scenarios::eval::wilson(0, 0), (0.0, 1.0));
/// ```
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    ((c - h).max(0.0), (c + h).min(1.0))
}

/// The episode of `task` in `split` drawn from `seed`, and the interior of its container:
/// what [`run_task`] runs, and what an [`crate::episode::Episode`] stepped by hand starts
/// from.
pub fn setup_task(
    suite: &Suite,
    split: &Split,
    task: &crate::suite::Task,
    seed: u64,
) -> Result<(crate::sample::EpisodeSetup, crate::catalogue::Interior), SampleError> {
    let setup = draw(suite, split, task, seed, &Placement::default())?;
    let interior = suite
        .catalogue
        .container(&task.container.object)
        .map(|c| c.interior())
        .ok_or_else(|| SampleError::Build {
            task: task.name.clone(),
            message: "unknown container".into(),
        })?;
    Ok((setup, interior))
}

/// Draws the episode of `task` in `split` from `seed` and runs it with `policy` under the
/// suite's limits: what `astra run`, `astra eval` and
/// `astra generate` each do per episode.
#[allow(clippy::too_many_arguments)]
pub fn run_task(
    model: &astra_robots::RobotModel,
    suite: &Suite,
    split: &Split,
    task: &crate::suite::Task,
    seed: u64,
    policy: &mut dyn Policy,
    on_step: &mut dyn FnMut(&mut astra_physics::Sim),
) -> Result<EpisodeRecord, EvalError> {
    let (setup, interior) = setup_task(suite, split, task, seed)?;
    run_episode(
        model,
        &setup,
        interior,
        policy,
        &EpisodeParams::of(suite),
        on_step,
    )
    .map_err(|source| EvalError::Episode {
        task: task.name.clone(),
        seed,
        source,
    })
}

/// Runs `each(index, task, seed)` for the episodes `indices` of `split`, in parallel: episode
/// `i` is the split's task `i mod (number of tasks)` with the seed `seed_of(i)`. The results
/// come back in the order of `indices`. Every episode runs even when one fails (generation
/// writes each as it ends: nothing of the others is lost); the error of the failed episode
/// that comes first in `indices` is returned. The one loop behind evaluation
/// ([`evaluate_split`]) and dataset generation (`astra generate`).
pub fn for_each_episode<T: Send, E: Send>(
    suite: &Suite,
    split: &Split,
    indices: &[usize],
    seed_of: &(dyn Fn(usize) -> u64 + Sync),
    each: &(dyn Fn(usize, &crate::suite::Task, u64) -> Result<T, E> + Sync),
) -> Result<Vec<T>, E> {
    let tasks: Vec<_> = suite.split_tasks(split).collect();
    let all: Vec<Result<T, E>> = indices
        .par_iter()
        .map(|&i| each(i, tasks[i % tasks.len()], seed_of(i)))
        .collect();
    all.into_iter().collect()
}

/// Runs the episodes `indices` of `split` (`0..n` for all of n; a shard `I/N` takes the
/// indices `≡ I mod N`) with the seeds [`episode_seed`]`(seed, split, i)`, with policies from
/// `make_policy` (one per episode, given the episode's seed), calling `done(index, record)` as
/// each finishes (in any order: they run in parallel). Records come back in the order of
/// `indices`.
pub fn evaluate_split(
    suite: &Suite,
    split: &str,
    indices: &[usize],
    seed: u64,
    make_policy: &(dyn Fn(u64) -> Box<dyn Policy> + Sync),
    done: &(dyn Fn(usize, &EpisodeRecord) + Sync),
) -> Result<Vec<EpisodeRecord>, EvalError> {
    let split: &Split = suite
        .split(split)
        .ok_or_else(|| EvalError::UnknownSplit(split.to_string()))?;
    let model = suite.robot();
    for_each_episode(
        suite,
        split,
        indices,
        &|i| episode_seed(seed, &split.name, i),
        &|i, task, s| {
            let mut policy = make_policy(s);
            let record = run_task(&model, suite, split, task, s, policy.as_mut(), &mut |_| {})?;
            done(i, &record);
            Ok(record)
        },
    )
}

/// Why an episode failed: the failure taxonomy `astra eval` counts per split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum FailureCause {
    /// The hand closed on (or lifted) an object other than the target.
    WrongObject,
    /// It closed on nothing (or beside the target) and never tried again.
    GraspMissed,
    /// Decisions ran out while it kept regrasping (two or more grasps, the target never
    /// carried to the container).
    RegraspsExhausted,
    /// The target was lifted, then left the hand before it was released.
    Dropped,
    /// The hand opened while carrying the target, and the target is not in the container.
    ReleasedOutside,
    /// The target was carried but never released before the decisions ran out.
    NotReleased,
    /// Most decisions' keyposes could not be planned (unreachable, colliding).
    PlanningFailed,
    /// The hand never closed at all (the policy lost track of the task's phase).
    NeverClosed,
    /// The suite's time limit.
    TimedOut,
    /// The policy gave up (an error).
    PolicyError,
}

impl FailureCause {
    /// Every cause, in table order.
    pub const ALL: [FailureCause; 10] = [
        FailureCause::WrongObject,
        FailureCause::GraspMissed,
        FailureCause::RegraspsExhausted,
        FailureCause::Dropped,
        FailureCause::ReleasedOutside,
        FailureCause::NotReleased,
        FailureCause::PlanningFailed,
        FailureCause::NeverClosed,
        FailureCause::TimedOut,
        FailureCause::PolicyError,
    ];

    /// The snake-case name used in JSON and tables.
    pub fn name(self) -> &'static str {
        match self {
            FailureCause::WrongObject => "wrong_object",
            FailureCause::GraspMissed => "grasp_missed",
            FailureCause::RegraspsExhausted => "regrasps_exhausted",
            FailureCause::Dropped => "dropped",
            FailureCause::ReleasedOutside => "released_outside",
            FailureCause::NotReleased => "not_released",
            FailureCause::PlanningFailed => "planning_failed",
            FailureCause::NeverClosed => "never_closed",
            FailureCause::TimedOut => "timed_out",
            FailureCause::PolicyError => "policy_error",
        }
    }

    /// The cause named `name` ([`Self::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }
}

/// The observation after step `i` of `r` (the next step's, or the final one).
fn after(r: &EpisodeRecord, i: usize) -> &crate::episode::Observation {
    r.steps
        .get(i + 1)
        .map_or(&r.final_observation, |s| &s.observation)
}

/// The object nearest to a keypose's TCP position (horizontally), and its distance, among the
/// non-container objects of `obs`.
fn nearest_object<'a>(
    obs: &'a crate::episode::Observation,
    p: &nalgebra::Vector3<f64>,
) -> Option<(&'a str, f64)> {
    obs.objects
        .iter()
        .filter(|o| !o.is_container)
        .map(|o| {
            (
                o.name.as_str(),
                (o.pose.translation.vector.xy() - p.xy()).norm(),
            )
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Where each grasp closed, in order (each `Close` keypose reached with the hand open before
/// it, as the runner counts `grasp_attempts`; not the closed-hand moves that carry the object
/// on): the non-container object whose centre was horizontally nearest the keypose as
/// observed then, and that distance (m). What a `wrong_object` failure went for.
pub fn grasp_objects(r: &EpisodeRecord) -> Vec<(String, f64)> {
    use crate::action::Gripper;
    let mut closed = false;
    let mut out = Vec::new();
    for s in &r.steps {
        if s.outcome != crate::episode::Outcome::Reached {
            continue;
        }
        let close = s.action.gripper == Gripper::Close;
        if close
            && !closed
            && let Some((n, d)) = nearest_object(&s.observation, &s.action.pose.translation.vector)
        {
            out.push((n.to_string(), d));
        }
        closed = close;
    }
    out
}

/// The cause of a failed episode (`None` for a success). Read from the record alone, in this
/// order: a time-out or a policy error as such; then, if the target was ever lifted, whether
/// it was released outside the container, dropped, or never released; if not, whether most
/// grasps closed nearer another object, most decisions failed to plan, the hand never
/// closed, one grasp missed, or several did.
pub fn classify(r: &EpisodeRecord) -> Option<FailureCause> {
    use crate::action::Gripper;
    use crate::episode::Outcome;
    if r.success {
        return None;
    }
    let why = r.failure.as_deref().unwrap_or("");
    if why.starts_with("time limit") {
        return Some(FailureCause::TimedOut);
    }
    if why.starts_with("the policy gave up") {
        return Some(FailureCause::PolicyError);
    }
    let target = r.target.as_str();
    let lifted = |o: &crate::episode::Observation| o.held.as_deref() == Some(target);
    let ever_lifted =
        r.steps.iter().any(|s| lifted(&s.observation)) || lifted(&r.final_observation);
    if ever_lifted {
        // Releases: an Open reached while the target was in the hand.
        let released = r.steps.iter().enumerate().any(|(i, s)| {
            s.action.gripper == Gripper::Open
                && s.outcome == Outcome::Reached
                && lifted(&s.observation)
                && !lifted(after(r, i))
        });
        if released {
            return Some(FailureCause::ReleasedOutside);
        }
        // Not released: still in the hand at the end, or it fell out on the way.
        return Some(if lifted(&r.final_observation) {
            FailureCause::NotReleased
        } else {
            FailureCause::Dropped
        });
    }
    let closes: Vec<usize> = r
        .steps
        .iter()
        .enumerate()
        .filter(|(_, s)| s.action.gripper == Gripper::Close && s.outcome == Outcome::Reached)
        .map(|(i, _)| i)
        .collect();
    let wrong = closes
        .iter()
        .filter(|&&i| {
            let s = &r.steps[i];
            let p = s.action.pose.translation.vector;
            let grasped_other = after(r, i).held.as_deref().is_some_and(|h| h != target);
            let nearer_other =
                nearest_object(&s.observation, &p).is_some_and(|(n, d)| n != target && d < 0.03);
            grasped_other || nearer_other
        })
        .count();
    if !closes.is_empty() && 2 * wrong > closes.len() {
        return Some(FailureCause::WrongObject);
    }
    if 2 * r.planning_failures > r.decision_steps.max(1) {
        return Some(FailureCause::PlanningFailed);
    }
    if r.grasp_attempts == 0 {
        return Some(FailureCause::NeverClosed);
    }
    if r.grasp_attempts == 1 {
        return Some(FailureCause::GraspMissed);
    }
    Some(FailureCause::RegraspsExhausted)
}

/// The horizontal distance (m) from the first grasp (the first `Close` keypose reached) to
/// the target's centre as observed then; `None` when the hand never closed.
pub fn first_grasp_error(r: &EpisodeRecord) -> Option<f64> {
    use crate::action::Gripper;
    let s = r.steps.iter().find(|s| {
        s.action.gripper == Gripper::Close && s.outcome == crate::episode::Outcome::Reached
    })?;
    let t = s.observation.object(&r.target)?;
    Some((t.pose.translation.vector.xy() - s.action.pose.translation.vector.xy()).norm())
}

/// How far the first grasp (the first `Close` keypose reached) was from the clean grasp of
/// the target as observed then ([`crate::expert::clean_grasp`] for the hand as it was).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspError {
    /// Horizontal distance to the target's centre (m; [`first_grasp_error`]).
    pub lateral: f64,
    /// Height above the clean grasp's (m; negative: lower).
    pub height: f64,
    /// Yaw from the clean grasp's, modulo a half turn (rad, in `[0, π/2]`: closing the other
    /// way round is the same grasp).
    pub yaw: f64,
}

/// The first grasp's [`GraspError`]; `None` when the hand never closed, or the target is not
/// a catalogue kind.
pub fn first_grasp_errors(r: &EpisodeRecord, catalogue: &crate::Catalogue) -> Option<GraspError> {
    use crate::action::Gripper;
    let s = r.steps.iter().find(|s| {
        s.action.gripper == Gripper::Close && s.outcome == crate::episode::Outcome::Reached
    })?;
    let t = s.observation.object(&r.target)?;
    let clean = crate::expert::clean_grasp(catalogue, t, &s.observation.tcp)?;
    let a = &s.action.pose;
    let d = (a.rotation.euler_angles().2 - clean.rotation.euler_angles().2)
        .rem_euclid(std::f64::consts::PI);
    Some(GraspError {
        lateral: (t.pose.translation.vector.xy() - a.translation.vector.xy()).norm(),
        height: a.translation.vector.z - clean.translation.vector.z,
        yaw: d.min(std::f64::consts::PI - d),
    })
}

/// Decision latencies (the wall time of each `Policy::act` call, s) as a histogram of
/// log-spaced bins, so that shards merge exactly and quantiles come out to within
/// [`Latency::RESOLUTION`] of the exact ones: bin 0 holds times below [`Latency::FLOOR_S`], bin
/// `k >= 1` those in `[FLOOR_S * 2^((k-1)/PER_OCTAVE), FLOOR_S * 2^(k/PER_OCTAVE))`, up to
/// [`Latency::MAX_BIN`] (which holds everything from about 12 days up).
///
/// ```
/// use astra_scenarios::eval::Latency;
/// let mut l = Latency::default();
/// for ms in 1..=100 {
///     l.add(ms as f64 * 1e-3);
/// }
/// let p50 = l.quantile(0.5).expect("some");
/// assert!((p50 - 0.050).abs() <= 0.050 * Latency::RESOLUTION);
/// assert_eq!(l.count(), 100);
/// ```
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Latency {
    /// Decisions per bin (absent: none).
    pub counts: std::collections::BTreeMap<u32, u64>,
    /// Their times, summed (s).
    pub sum_s: f64,
    /// The longest (s).
    pub max_s: f64,
}

impl Latency {
    /// The lower edge of bin 1 (s).
    pub const FLOOR_S: f64 = 1e-6;
    /// Bins per doubling of the time.
    pub const PER_OCTAVE: u32 = 16;
    /// The last bin.
    pub const MAX_BIN: u32 = 40 * Self::PER_OCTAVE;
    /// The largest relative error of a quantile (half a bin in the log: 2^(1/32) - 1).
    pub const RESOLUTION: f64 = 0.0219;

    /// The bin of a time `s` (s): bin 0 below the floor and for NaN, [`Self::MAX_BIN`] from
    /// about 12 days up (infinity included); [`Self::add`] counts a negative or non-finite
    /// time as 0.
    pub fn bin(s: f64) -> u32 {
        if s.is_nan() || s < Self::FLOOR_S {
            return 0;
        }
        let k = ((s / Self::FLOOR_S).log2() * f64::from(Self::PER_OCTAVE)).floor();
        (k.min(f64::from(Self::MAX_BIN - 1)) as u32) + 1
    }

    /// The geometric centre of bin `k` (s; bin 0: half the floor).
    pub fn centre(k: u32) -> f64 {
        if k == 0 {
            return Self::FLOOR_S / 2.0;
        }
        Self::FLOOR_S * 2f64.powf((f64::from(k) - 0.5) / f64::from(Self::PER_OCTAVE))
    }

    /// Counts one decision of `s` seconds.
    pub fn add(&mut self, s: f64) {
        let s = if s.is_finite() { s.max(0.0) } else { 0.0 };
        *self.counts.entry(Self::bin(s)).or_default() += 1;
        self.sum_s += s;
        self.max_s = self.max_s.max(s);
    }

    /// Adds another histogram (merging shards).
    pub fn merge(&mut self, o: &Latency) {
        for (k, n) in &o.counts {
            *self.counts.entry(*k).or_default() += n;
        }
        self.sum_s += o.sum_s;
        self.max_s = self.max_s.max(o.max_s);
    }

    /// Decisions counted.
    pub fn count(&self) -> u64 {
        self.counts.values().sum()
    }

    /// Their mean (s; `None` without any).
    pub fn mean(&self) -> Option<f64> {
        let n = self.count();
        (n > 0).then(|| self.sum_s / n as f64)
    }

    /// The `q`-quantile (nearest rank: the smallest time with at least `q` of the decisions at
    /// or below it) as its bin's centre, never above the longest time (s; `None` without any).
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let n = self.count();
        if n == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * n as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (k, c) in &self.counts {
            seen += c;
            if seen >= rank {
                return Some(Self::centre(*k).min(self.max_s));
            }
        }
        Some(self.max_s)
    }
}

/// Episode counts of a split or overall.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Tally {
    /// Episodes run.
    pub episodes: usize,
    /// Successful ones.
    pub successes: usize,
    /// Grasp attempts, summed.
    pub grasp_attempts: usize,
    /// Regrasps, summed.
    pub regrasps: usize,
    /// Decisions, summed.
    pub decision_steps: usize,
    /// Simulated seconds, summed.
    pub sim_time_s: f64,
    /// Wall seconds, summed over episodes (not elapsed time: episodes run in parallel).
    pub wall_time_s: f64,
    /// Failed episodes by cause ([`classify`]).
    pub causes: std::collections::BTreeMap<FailureCause, usize>,
    /// Episodes whose hand closed at least once ([`first_grasp_error`]).
    pub first_grasps: usize,
    /// Their first grasps' distances to the target's centre, summed (m).
    pub first_grasp_error_sum: f64,
    /// Those within 1 cm of the target's centre.
    pub first_grasps_within_1cm: usize,
    /// Those within 2 cm.
    pub first_grasps_within_2cm: usize,
    /// First grasps measured against the clean grasp ([`first_grasp_errors`]: the target's
    /// shape known); the denominator of the next two (results written before these were
    /// measured have none).
    pub first_grasps_posed: usize,
    /// First grasps within 1 cm of the clean grasp's height ([`GraspError::height`]).
    pub first_grasps_height_within_1cm: usize,
    /// First grasps within 10° of the clean grasp's yaw ([`GraspError::yaw`]).
    pub first_grasps_yaw_within_10deg: usize,
    /// Their yaw errors, summed (rad).
    pub first_grasp_yaw_error_sum: f64,
    /// Episodes whose disturbance happened ([`crate::episode::DisturbanceRecord::at_s`]).
    pub disturbed: usize,
    /// Those in which the hand held the target again afterwards.
    pub recovered: usize,
    /// Their times from the disturbance to holding the target, summed (s).
    pub recovery_time_sum: f64,
    /// Episodes and successes by the paper's difficulty of the target at its size
    /// ([`crate::catalogue::ObjectType::difficulty_at`]; results written before these were
    /// counted have none).
    pub by_difficulty: std::collections::BTreeMap<crate::catalogue::Difficulty, (usize, usize)>,
    /// The policy's decision times ([`EpisodeRecord::decision_times_s`]; results written
    /// before they were measured have none).
    pub latency: Latency,
}

impl Tally {
    /// Adds an episode of a suite over `catalogue` (the target's shape for the first grasp's
    /// height and yaw errors).
    pub fn add(&mut self, r: &EpisodeRecord, catalogue: &crate::Catalogue) {
        self.episodes += 1;
        self.successes += usize::from(r.success);
        self.grasp_attempts += r.grasp_attempts;
        self.regrasps += r.regrasps;
        self.decision_steps += r.decision_steps;
        self.sim_time_s += r.sim_time_s;
        self.wall_time_s += r.wall_time_s;
        if let Some(c) = classify(r) {
            *self.causes.entry(c).or_default() += 1;
        }
        if let Some(e) = first_grasp_error(r) {
            self.first_grasps += 1;
            self.first_grasp_error_sum += e;
            self.first_grasps_within_1cm += usize::from(e <= 0.01);
            self.first_grasps_within_2cm += usize::from(e <= 0.02);
        }
        if let Some(e) = first_grasp_errors(r, catalogue) {
            self.first_grasps_posed += 1;
            self.first_grasps_height_within_1cm += usize::from(e.height.abs() <= 0.01);
            self.first_grasps_yaw_within_10deg += usize::from(e.yaw <= 10f64.to_radians());
            self.first_grasp_yaw_error_sum += e.yaw;
        }
        if let Some(d) = target_difficulty(r, catalogue) {
            let e = self.by_difficulty.entry(d).or_default();
            e.0 += 1;
            e.1 += usize::from(r.success);
        }
        for &t in &r.decision_times_s {
            self.latency.add(t);
        }
        if let Some(d) = r.disturbance.as_ref().filter(|d| d.at_s.is_some()) {
            self.disturbed += 1;
            if let Some(t) = d.recovered_s {
                self.recovered += 1;
                self.recovery_time_sum += t;
            }
        }
    }

    /// Mean time from a disturbance to holding the target again (s; `None` without any).
    pub fn mean_recovery_s(&self) -> Option<f64> {
        (self.recovered > 0).then(|| self.recovery_time_sum / self.recovered as f64)
    }

    /// Mean distance of the first grasps to the target's centre (m; `None` without any).
    pub fn mean_first_grasp_error(&self) -> Option<f64> {
        (self.first_grasps > 0).then(|| self.first_grasp_error_sum / self.first_grasps as f64)
    }

    /// Adds another tally (merging shards).
    pub fn merge(&mut self, o: &Tally) {
        self.episodes += o.episodes;
        self.successes += o.successes;
        self.grasp_attempts += o.grasp_attempts;
        self.regrasps += o.regrasps;
        self.decision_steps += o.decision_steps;
        self.sim_time_s += o.sim_time_s;
        self.wall_time_s += o.wall_time_s;
        for (c, n) in &o.causes {
            *self.causes.entry(*c).or_default() += n;
        }
        self.first_grasps += o.first_grasps;
        self.first_grasp_error_sum += o.first_grasp_error_sum;
        self.first_grasps_within_1cm += o.first_grasps_within_1cm;
        self.first_grasps_within_2cm += o.first_grasps_within_2cm;
        self.first_grasps_posed += o.first_grasps_posed;
        self.first_grasps_height_within_1cm += o.first_grasps_height_within_1cm;
        self.first_grasps_yaw_within_10deg += o.first_grasps_yaw_within_10deg;
        self.first_grasp_yaw_error_sum += o.first_grasp_yaw_error_sum;
        self.disturbed += o.disturbed;
        self.recovered += o.recovered;
        self.recovery_time_sum += o.recovery_time_sum;
        for (d, (n, k)) in &o.by_difficulty {
            let e = self.by_difficulty.entry(*d).or_default();
            e.0 += n;
            e.1 += k;
        }
        self.latency.merge(&o.latency);
    }

    /// Success rate (0 for no episodes).
    pub fn rate(&self) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            self.successes as f64 / self.episodes as f64
        }
    }

    /// Wilson 95 % interval of the success rate.
    pub fn ci95(&self) -> (f64, f64) {
        wilson(self.successes, self.episodes)
    }
}

/// The paper's difficulty of an episode's target at its size, from the record's last
/// observation of it and `catalogue` (`None` where the target or its kind is unknown).
pub fn target_difficulty(
    r: &EpisodeRecord,
    catalogue: &crate::Catalogue,
) -> Option<crate::catalogue::Difficulty> {
    let o = r.final_observation.object(&r.target)?;
    Some(catalogue.object(&o.kind)?.difficulty_at(o.size))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Times spread over five decades (0.1 ms to 10 s), log-uniform, from a fixed seed.
    fn times(seed: u64, n: usize) -> Vec<f64> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        (0..n)
            .map(|_| 1e-4 * 10f64.powf(5.0 * rng.random::<f64>()))
            .collect()
    }

    /// The nearest-rank quantile of `xs`, by definition.
    fn exact(xs: &[f64], q: f64) -> f64 {
        let mut v = xs.to_vec();
        v.sort_by(f64::total_cmp);
        let rank = ((q * v.len() as f64).ceil() as usize).max(1);
        v[rank - 1]
    }

    #[test]
    fn latency_quantiles_are_the_exact_ones_to_within_half_a_bin() {
        let xs = times(7, 5000);
        let mut l = Latency::default();
        xs.iter().for_each(|&x| l.add(x));
        assert_eq!(l.count(), 5000);
        for q in [0.0, 0.01, 0.25, 0.5, 0.9, 0.95, 0.99, 1.0] {
            let (got, want) = (l.quantile(q).expect("some"), exact(&xs, q));
            assert!(
                (got / want - 1.0).abs() <= Latency::RESOLUTION,
                "q {q}: {got} against {want}"
            );
        }
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((l.mean().expect("some") - mean).abs() <= 1e-12 * mean);
        assert_eq!(l.max_s, xs.iter().copied().fold(0.0, f64::max));
        // Every time lies inside its bin, and the bin's centre within the resolution of it.
        for &x in &xs {
            let k = Latency::bin(x);
            let lo = Latency::FLOOR_S * 2f64.powf(f64::from(k - 1) / 16.0);
            let hi = Latency::FLOOR_S * 2f64.powf(f64::from(k) / 16.0);
            assert!(
                lo <= x * (1.0 + 1e-12) && x < hi * (1.0 + 1e-12),
                "{x} in bin {k}"
            );
            assert!((Latency::centre(k) / x - 1.0).abs() <= Latency::RESOLUTION);
        }
        assert_eq!(Latency::default().quantile(0.5), None);
    }

    #[test]
    fn latency_histograms_merge_into_the_histogram_of_all_their_times() {
        let (a, b) = (times(1, 300), times(2, 700));
        let (mut la, mut lb, mut all) =
            (Latency::default(), Latency::default(), Latency::default());
        a.iter().for_each(|&x| la.add(x));
        b.iter().for_each(|&x| lb.add(x));
        a.iter().chain(&b).for_each(|&x| all.add(x));
        la.merge(&lb);
        assert_eq!(la.counts, all.counts);
        assert_eq!(la.max_s, all.max_s);
        assert!((la.sum_s - all.sum_s).abs() <= 1e-12 * all.sum_s);
        // Times below the floor, beyond the last bin, negative or not a number: counted, in
        // the end bins.
        let mut odd = Latency::default();
        for x in [0.0, 1e-9, -1.0, f64::NAN, f64::INFINITY, 1e12] {
            odd.add(x);
        }
        assert_eq!(odd.count(), 6);
        assert_eq!(odd.counts.get(&0), Some(&5));
        assert_eq!(odd.counts.get(&Latency::MAX_BIN), Some(&1));
        assert_eq!(odd.max_s, 1e12);
    }
}
