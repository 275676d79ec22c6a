//! Sampled joint trajectories as files, and their check against a robot and a scene: the JSON
//! that `astra plan --out` writes and `astra check-trajectory` and `astra sim --trajectory`
//! read.
//!
//! ```json
//! {"joint_names": ["panda_joint1", ...], "duration": 1.42, "dt": 0.001, "plan_time_s": 0.003,
//!  "samples": [{"t": 0.0, "q": [...], "qd": [...], "qdd": [...]}, ...]}
//! ```
//!
//! `q`, `qd` and `qdd` hold one value per configuration index (the robot's independent
//! joints, in [`RobotModel::dof_names`] order), in rad (or m), rad/s and rad/s²; unknown fields
//! are refused. [`SampledTrajectory::check`] finds every sample outside a position, velocity
//! or acceleration limit, every jerk (from consecutive accelerations) above its limit, the
//! first collision between consecutive samples at a given resolution, and an end that is not
//! at rest.
//!
//! ```
//! use astra_control::sampled::SampledTrajectory;
//! use astra_control::trajectory::{JointState, TrajectoryGenerator};
//! let panda = astra_robots::panda();
//! let ready = panda.configuration("ready").unwrap().to_vec();
//! let mut goal = ready.clone();
//! goal[0] += 0.3;
//! let mut generator = TrajectoryGenerator::new(&panda, 1.0).unwrap();
//! let traj = generator
//!     .state_to_state(&JointState::at_rest(&ready), &JointState::at_rest(&goal))
//!     .unwrap();
//! let file = SampledTrajectory::from_trajectory(&panda, &traj, 0.01, 0.0);
//! let back = SampledTrajectory::from_json(&file.to_json(), "<memory>").unwrap();
//! assert_eq!(back, file);
//! let problems = back.check(&panda, &astra_control::Scene::default(), 0.005).unwrap();
//! assert!(problems.is_empty(), "{problems:?}");
//! ```

use std::path::Path;

use astra_robots::RobotModel;
use serde::{Deserialize, Serialize};

use crate::collision::CollisionChecker;
use crate::scene::Scene;
use crate::trajectory::{JointTrajectory, LimitKind};

/// One sample: time and the joints' positions, velocities and accelerations (a file's
/// record: [`crate::trajectory::TrajectoryPoint`] without the jerk, which files do not carry).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// Positions.
    pub q: Vec<f64>,
    /// Velocities.
    pub qd: Vec<f64>,
    /// Accelerations.
    pub qdd: Vec<f64>,
}

/// A trajectory file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampledTrajectory {
    /// The configuration indices' joint names.
    pub joint_names: Vec<String>,
    /// Duration (s).
    pub duration: f64,
    /// The sampling step (s).
    pub dt: f64,
    /// How long planning took (s; 0 when not planned).
    pub plan_time_s: f64,
    /// The samples, times increasing.
    pub samples: Vec<Sample>,
}

/// Why a trajectory file cannot be read, written or checked.
#[derive(Debug, thiserror::Error)]
pub enum SampledError {
    /// The file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// Not a trajectory file.
    #[error("{source_name}: not a trajectory file: {message}")]
    Parse {
        /// Where the text came from.
        source_name: String,
        /// What the JSON parser said (with line and column).
        message: String,
    },
    /// It does not fit the robot, or holds a bad value.
    #[error("{0}")]
    Invalid(String),
    /// The collision check failed (a configuration of the wrong length).
    #[error(transparent)]
    Collision(#[from] crate::collision::CollisionError),
}

/// What is wrong at a sample.
#[derive(Debug, Clone, PartialEq)]
pub enum ProblemKind {
    /// A position, velocity, acceleration or jerk beyond its limit.
    Limit(LimitKind),
    /// Two bodies in contact.
    Collision,
    /// The last sample still moves.
    NotAtRest,
}

impl ProblemKind {
    /// `position`, `velocity`, `acceleration`, `jerk`, `collision` or `not at rest at the end`.
    pub fn name(&self) -> &'static str {
        match self {
            ProblemKind::Limit(k) => k.as_str(),
            ProblemKind::Collision => "collision",
            ProblemKind::NotAtRest => "not at rest at the end",
        }
    }
}

/// One problem [`SampledTrajectory::check`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// When (s).
    pub t: f64,
    /// What.
    pub kind: ProblemKind,
    /// The joint, for a limit.
    pub joint: Option<String>,
    /// The value, for a limit.
    pub value: Option<f64>,
    /// The limit.
    pub limit: Option<f64>,
    /// The two bodies, for a collision.
    pub bodies: Option<[String; 2]>,
}

impl SampledTrajectory {
    /// `traj` sampled every `dt` seconds (and at its end), for `model`'s joints.
    pub fn from_trajectory(
        model: &RobotModel,
        traj: &JointTrajectory,
        dt: f64,
        plan_time_s: f64,
    ) -> Self {
        Self {
            joint_names: model.dof_names().iter().map(|s| s.to_string()).collect(),
            duration: traj.duration(),
            dt,
            plan_time_s,
            samples: traj
                .samples(dt)
                .into_iter()
                .map(|p| Sample {
                    t: p.t,
                    q: p.q,
                    qd: p.qd,
                    qdd: p.qdd,
                })
                .collect(),
        }
    }

    /// Parses the JSON of a trajectory file (`source` names it in errors).
    pub fn from_json(text: &str, source: &str) -> Result<Self, SampledError> {
        serde_json::from_str(text).map_err(|e| SampledError::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        })
    }

    /// Reads a trajectory file.
    pub fn read(path: &Path) -> Result<Self, SampledError> {
        let text = astra_fs::read_text(path).map_err(|e| SampledError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// The file's JSON (one line).
    pub fn to_json(&self) -> String {
        // Plain numbers and strings: serialising cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Writes the file whole or not at all ([`astra_fs::write_atomic`]).
    pub fn write(&self, path: &Path) -> Result<(), SampledError> {
        astra_fs::write_atomic(path, self.to_json().as_bytes()).map_err(|e| SampledError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })
    }

    /// An error unless the file fits `model` (its joint names, in order; `nq` values per
    /// sample), every value is finite and the times increase.
    pub fn validate(&self, model: &RobotModel) -> Result<(), SampledError> {
        let names = model.dof_names();
        if self.joint_names.len() != names.len()
            || self.joint_names.iter().zip(&names).any(|(a, b)| a != b)
        {
            return Err(SampledError::Invalid(format!(
                "joint names {:?} do not match the robot's {:?}",
                self.joint_names, names
            )));
        }
        let nq = model.nq();
        for (k, s) in self.samples.iter().enumerate() {
            if s.q.len() != nq || s.qd.len() != nq || s.qdd.len() != nq {
                return Err(SampledError::Invalid(format!(
                    "sample {k}: q, qd and qdd need {nq} values each"
                )));
            }
            if !s.t.is_finite()
                || s.q
                    .iter()
                    .chain(&s.qd)
                    .chain(&s.qdd)
                    .any(|v| !v.is_finite())
            {
                return Err(SampledError::Invalid(format!(
                    "sample {k}: a value is not finite"
                )));
            }
            if k > 0 && s.t <= self.samples[k - 1].t {
                return Err(SampledError::Invalid(format!(
                    "sample {k}: times must increase"
                )));
            }
        }
        Ok(())
    }

    /// Every problem of the trajectory for `model` in `scene`, in time order: samples beyond a
    /// position (1e-6 of slack), velocity or acceleration limit (relative 1e-6), jerks from
    /// consecutive accelerations beyond the jerk limit (relative 1e-3: a finite difference),
    /// the first collision between consecutive samples at `resolution` (m; the checker's
    /// motion check), and an end not at rest. Refuses a file [`Self::validate`] refuses.
    pub fn check(
        &self,
        model: &RobotModel,
        scene: &Scene,
        resolution: f64,
    ) -> Result<Vec<Problem>, SampledError> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(SampledError::Invalid(format!(
                "the resolution must be a positive number of metres, not {resolution}"
            )));
        }
        self.validate(model)?;
        let names = model.dof_names();
        let nq = model.nq();
        let checker = CollisionChecker::new(model, scene);
        let mut data = checker.data();
        let mut problems = Vec::new();
        let tol = 1e-6;
        let mut push = |t: f64, kind: LimitKind, joint: usize, value: f64, limit: f64| {
            problems.push(Problem {
                t,
                kind: ProblemKind::Limit(kind),
                joint: Some(names[joint].to_string()),
                value: Some(value),
                limit: Some(limit),
                bodies: None,
            });
        };
        for (k, s) in self.samples.iter().enumerate() {
            for d in 0..nq {
                let l = model.dof_limits(d);
                if s.q[d] < l.lower - tol {
                    push(s.t, LimitKind::Position, d, s.q[d], l.lower);
                } else if s.q[d] > l.upper + tol {
                    push(s.t, LimitKind::Position, d, s.q[d], l.upper);
                }
                if s.qd[d].abs() > l.velocity * (1.0 + tol) {
                    push(s.t, LimitKind::Velocity, d, s.qd[d], l.velocity);
                }
                if let Some(a) = l.acceleration
                    && s.qdd[d].abs() > a * (1.0 + tol)
                {
                    push(s.t, LimitKind::Acceleration, d, s.qdd[d], a);
                }
                if k > 0
                    && let Some(j) = l.jerk
                {
                    let prev = &self.samples[k - 1];
                    let jerk = (s.qdd[d] - prev.qdd[d]) / (s.t - prev.t);
                    if jerk.abs() > j * (1.0 + 1e-3) {
                        push(s.t, LimitKind::Jerk, d, jerk, j);
                    }
                }
            }
        }
        for (k, s) in self.samples.iter().enumerate() {
            let hit = if k == 0 {
                checker.first_collision(&mut data, &s.q)?.map(|p| (s.t, p))
            } else {
                let prev = &self.samples[k - 1];
                match checker.first_collision_on_motion(&mut data, &prev.q, &s.q, resolution)? {
                    Some(u) => {
                        let q: Vec<f64> = prev
                            .q
                            .iter()
                            .zip(&s.q)
                            .map(|(a, b)| a + u * (b - a))
                            .collect();
                        checker
                            .first_collision(&mut data, &q)?
                            .map(|p| (prev.t + u * (s.t - prev.t), p))
                    }
                    None => None,
                }
            };
            if let Some((t, (a, b))) = hit {
                problems.push(Problem {
                    t,
                    kind: ProblemKind::Collision,
                    joint: None,
                    value: None,
                    limit: None,
                    bodies: Some([
                        checker.body_name(a).to_string(),
                        checker.body_name(b).to_string(),
                    ]),
                });
            }
        }
        if let Some(last) = self.samples.last()
            && last.qd.iter().chain(&last.qdd).any(|v| v.abs() > 1e-6)
        {
            problems.push(Problem {
                t: last.t,
                kind: ProblemKind::NotAtRest,
                joint: None,
                value: None,
                limit: None,
                bodies: None,
            });
        }
        problems.sort_by(|a, b| a.t.total_cmp(&b.t));
        Ok(problems)
    }
}
