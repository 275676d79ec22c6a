//! Task suites (`scenarios/suites/*.toml`): pick-and-place tasks (a target object into a
//! container) grouped into splits, mirroring the paper's ManiSkill protocol (§4, appendix).
//!
//! ```toml
//! [suite]
//! name = "eval"
//! max_decision_steps = 20      # policy decisions per episode
//! time_limit_s = 60.0          # simulated seconds per episode
//! include = ["train.toml"]     # optional: suites whose tasks this one uses too (not their splits)
//! catalogue = "../catalogue.toml"  # optional: default the built-in catalogue
//! rolling_resistance = 0.001   # optional (m): the simulator's, default SimOptions' (1 mm)
//! raise_grasps = true          # optional: grasp goals the palm would reach raised (default false)
//! collision_model = "meshes"   # optional: the robot the executor plans for (default "capsules")
//!
//! [[split]]                    # what is evaluated: a task group with a distractor count
//! name = "seen_2_4"
//! group = "seen"
//! distractors = [2, 4]         # inclusive range, drawn per episode
//! scale = [0.85, 1.15]         # optional: per-object length jitter of target and distractors
//! stretch = [0.8, 3.0]         # optional: per-object height jitter of boxes and cylinders
//! distractor_words = "tasks"   # optional: distractors only in words the split's tasks name
//! disturbance = { kind = "target", distance = [0.03, 0.08] }  # optional, see `Disturbance`
//!
//! [[task]]
//! name = "red_apple_into_blue_bin"
//! group = "seen"
//! target = { object = "apple", color = "red" }          # size = "small" | "regular" | "large"
//! container = { object = "bin", color = "blue" }
//! ```
//!
//! Every task is tagged with the paper's difficulty (from its target at its size, see
//! [`crate::catalogue::ObjectType::difficulty_at`]). Errors name the file, the entry and the
//! field: unknown objects or colours, targets that do not fit the hand, splits of groups
//! without tasks, duplicate names.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::catalogue::{Catalogue, CatalogueError, Difficulty, GraspKind, MAX_GRASP_WIDTH, Size};
use crate::language;

/// The most distractors a split may ask for.
pub const MAX_DISTRACTORS: usize = 10;

/// The target of a task.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// A catalogue object.
    pub object: String,
    /// One of its colours.
    pub color: String,
    /// Its size.
    #[serde(default = "regular")]
    pub size: Size,
}

fn regular() -> Size {
    Size::Regular
}

/// The container of a task.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContainerSpec {
    /// A catalogue container.
    pub object: String,
    /// One of its colours.
    pub color: String,
}

/// A pick-and-place task.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    /// Unique name.
    pub name: String,
    /// The group splits select tasks by (`seen`, `unseen_color`, ...).
    pub group: String,
    /// What to pick.
    pub target: TargetSpec,
    /// Where to place it.
    pub container: ContainerSpec,
    /// Filled in on loading: the paper's difficulty level.
    #[serde(skip, default = "easy")]
    pub difficulty: Difficulty,
}

fn easy() -> Difficulty {
    Difficulty::Easy
}

impl Task {
    /// `small red apple`.
    pub fn target_words(&self) -> String {
        let mut w = vec![self.target.color.clone()];
        if let Some(s) = self.target.size.word() {
            w.insert(0, s.to_string());
        }
        w.push(self.target.object.replace('_', " "));
        w.join(" ")
    }

    /// `blue bin`.
    pub fn container_words(&self) -> String {
        format!(
            "{} {}",
            self.container.color,
            self.container.object.replace('_', " ")
        )
    }

    /// The prompt from template `template` (see [`language::TEMPLATES`]).
    ///
    /// ```
    /// let suite = astra_scenarios::Suite::builtin_train();
    /// let task = suite.task("red_apple_into_blue_bin").unwrap();
    /// assert_eq!(task.prompt(0), "pick the red apple and place it into the blue bin");
    /// ```
    pub fn prompt(&self, template: usize) -> String {
        language::prompt(template, &self.target_words(), &self.container_words())
    }
}

/// A split: the tasks of one group, each with a distractor count drawn from a range.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Split {
    /// Name (`seen_2_4`).
    pub name: String,
    /// The task group it evaluates.
    pub group: String,
    /// Inclusive range of distractors per episode.
    pub distractors: [usize; 2],
    /// Optional scale jitter `[lo, hi]`: every length of the target and of each distractor
    /// is multiplied by a factor drawn uniformly from it per episode and object (on top of
    /// the size word's [`Size::scale`]; the prompt's words stay the same), so that the same
    /// word comes at different heights and widths. A target is drawn no wider than the hand
    /// opens ([`MAX_GRASP_WIDTH`]). Without it, objects have their catalogue size.
    #[serde(default)]
    pub scale: Option<[f64; 2]>,
    /// Optional height jitter `[lo, hi]`: the height of each box- or cylinder-shaped target
    /// and distractor (its own vertical extent, [`crate::catalogue::ObjectType::stretches`])
    /// is multiplied by a factor drawn uniformly from it per episode and object, on top of
    /// `scale`, and capped so that it stands no taller than
    /// [`crate::catalogue::MAX_ASPECT`] times its narrower side; the prompt's words stay the
    /// same. It gives the training data objects of one word at many heights, taller than
    /// any kind of the catalogue is, so that a policy reads the height from the object
    /// tokens. Without it, heights follow `scale` alone.
    #[serde(default)]
    pub stretch: Option<[f64; 2]>,
    /// Optional disturbance of every episode ([`Disturbance`]).
    #[serde(default)]
    pub disturbance: Option<Disturbance>,
    /// Which words a distractor may carry ([`DistractorWords`]; default: any catalogue
    /// object in any of its colours).
    #[serde(default)]
    pub distractor_words: DistractorWords,
}

/// Which objects a split's distractors are drawn from.
///
/// A training split whose distractors come from the whole catalogue shows the policy the
/// colour and kind words of the evaluation's unseen tasks (`purple`, `can`) on distractors
/// only, so those words are not unseen: the policy learns that they are never the target.
/// `tasks` keeps them out of the training data.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistractorWords {
    /// Any catalogue object in any of its colours (but the target's kind in its colour).
    #[default]
    Catalogue,
    /// Only kinds that a target of the split's tasks is, or that no task can name
    /// (distractor-only objects, `grasp = "none"`), in colours that a target or container of
    /// the split's tasks has.
    Tasks,
}

/// A disturbance an evaluation split applies once per episode, drawn from the episode's seed
/// ([`crate::sample::DrawnDisturbance`]) and recorded in the episode record.
///
/// ```toml
/// disturbance = { kind = "target", distance = [0.03, 0.08] }
/// ```
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Disturbance {
    /// The target is moved `distance` (m, drawn from the range) in a random horizontal
    /// direction, at rest, at a random moment of the first approach: between
    /// [`TARGET_DISTURBANCE_WINDOW_S`] into the episode, and before the hand first closes
    /// (a close that comes earlier is preceded by the move). Where that spot is not free
    /// (another body, the robot), the direction turns 45° at a time.
    Target {
        /// `[lo, hi]` (m).
        distance: [f64; 2],
    },
    /// The held target is knocked out of the hand once during the carry: after it has been
    /// held [`GRASP_DISTURBANCE_DELAY_S`] (drawn) at least 3 cm above where it was grasped,
    /// the fingers open and it gets a horizontal push of `speed` (m/s, drawn from the range)
    /// in a random direction, so it falls back on the table (the simulator has no rolling
    /// resistance: a pushed ball rolls on until something stops it).
    Grasp {
        /// `[lo, hi]` (m/s).
        speed: [f64; 2],
    },
    /// The arm is bumped once during a motion: the hand pushed with a horizontal force of
    /// `force` (N, drawn from the range) in a random direction for [`ARM_PUSH_S`], at the
    /// first moment after a time drawn from [`ARM_DISTURBANCE_WINDOW_S`] that the arm moves.
    Arm {
        /// `[lo, hi]` (N).
        force: [f64; 2],
    },
}

/// How long an arm disturbance pushes (s).
pub const ARM_PUSH_S: f64 = 0.05;

/// When an arm disturbance may start (s into the episode; it waits for the arm to move).
pub const ARM_DISTURBANCE_WINDOW_S: [f64; 2] = [0.5, 8.0];

/// How long the lifted target is held before a grasp disturbance (s, drawn from the range).
pub const GRASP_DISTURBANCE_DELAY_S: [f64; 2] = [0.1, 1.0];

/// When a target disturbance may happen (s into the episode).
pub const TARGET_DISTURBANCE_WINDOW_S: [f64; 2] = [0.2, 3.0];

/// The widest scale jitter a split may ask for.
pub const SCALE_RANGE: [f64; 2] = [0.5, 1.5];

/// The widest height jitter ([`Split::stretch`]) a split may ask for.
pub const STRETCH_RANGE: [f64; 2] = [0.5, 4.0];

/// Why [`Suite::resolve`] found no episode to run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ResolveError {
    /// No split of that name.
    #[error("{suite}: no split \"{split}\" (splits: {})", splits.join(", "))]
    NoSplit {
        /// The suite's file.
        suite: String,
        /// The name asked for.
        split: String,
        /// The suite's splits.
        splits: Vec<String>,
    },
    /// No task of that name.
    #[error("{suite}: no task \"{task}\" (tasks: {})", tasks.join(", "))]
    NoTask {
        /// The suite's file.
        suite: String,
        /// The name asked for.
        task: String,
        /// The suite's tasks.
        tasks: Vec<String>,
    },
    /// The suite has no tasks to draw from.
    #[error("{suite}: the suite has no tasks")]
    NoTasks {
        /// The suite's file.
        suite: String,
    },
    /// The split runs another group.
    #[error("split \"{split}\" does not run task \"{task}\" (group {group})")]
    WrongGroup {
        /// The split.
        split: String,
        /// The task.
        task: String,
        /// The task's group.
        group: String,
    },
    /// No split runs the task's group.
    #[error("{suite}: no split runs task \"{task}\"")]
    Unrun {
        /// The suite's file.
        suite: String,
        /// The task.
        task: String,
    },
}

/// A task suite.
#[derive(Debug, Clone)]
pub struct Suite {
    /// Its name.
    pub name: String,
    /// The file it was read from.
    pub source: String,
    /// Policy decisions per episode.
    pub max_decision_steps: usize,
    /// Simulated seconds per episode.
    pub time_limit_s: f64,
    /// The splits.
    pub splits: Vec<Split>,
    /// The tasks (included suites' first).
    pub tasks: Vec<Task>,
    /// The catalogue the tasks refer to.
    pub catalogue: Catalogue,
    /// The simulator's rolling resistance in this suite's episodes (m, the lever arm of
    /// `astra_physics::SimOptions::rolling_resistance`); `None`: the simulator's default.
    /// How far an object a finger nudged rolls, and so how a missed grasp of a round object
    /// ends, depends on it (BENCHMARKS.md, "Rolling resistance").
    pub rolling_resistance: Option<f64>,
    /// Whether the executor raises a goal of the empty hand at which it would touch the object
    /// it goes for with more than its fingers ([`crate::episode::EpisodeParams::raise_grasps`]; default false).
    pub raise_grasps: bool,
    /// The robot model of this suite's episodes: what the executor plans for and the
    /// simulator moves ([`Suite::robot`]).
    pub collision_model: CollisionModel,
}

/// Which collision shapes the built-in Panda has in a suite's episodes (the suite's
/// `collision_model`, `astra eval --collision-model`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionModel {
    /// [`astra_robots::panda`]: capsules grown by the 1 cm margin; Franka's meshes stick out
    /// of them by up to 6 cm (link 5's elbow housing, `robots/tests/collision_meshes.rs`).
    #[default]
    Capsules,
    /// [`astra_robots::panda_meshes`]: the convex hulls of Franka's collision meshes grown by
    /// the margin, so the real arm stays the margin clear of what the plan avoids; slower to
    /// check.
    Meshes,
}

impl CollisionModel {
    /// Its name in suite files and on the command line: `capsules`, `meshes`.
    pub fn name(self) -> &'static str {
        match self {
            CollisionModel::Capsules => "capsules",
            CollisionModel::Meshes => "meshes",
        }
    }

    /// The built-in Panda with these collision shapes.
    pub fn robot(self) -> astra_robots::RobotModel {
        match self {
            CollisionModel::Capsules => astra_robots::panda(),
            CollisionModel::Meshes => astra_robots::panda_meshes(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSuite {
    suite: RawHeader,
    #[serde(default)]
    split: Vec<toml::Value>,
    #[serde(default)]
    task: Vec<toml::Value>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHeader {
    name: String,
    #[serde(default = "default_steps")]
    max_decision_steps: usize,
    #[serde(default = "default_time")]
    time_limit_s: f64,
    #[serde(default)]
    include: Vec<PathBuf>,
    catalogue: Option<PathBuf>,
    rolling_resistance: Option<f64>,
    #[serde(default)]
    raise_grasps: bool,
    #[serde(default)]
    collision_model: CollisionModel,
}

fn default_steps() -> usize {
    20
}

fn default_time() -> f64 {
    60.0
}

/// The suites of `scenarios/suites/`, embedded in the program: (file name, text). Their
/// includes name each other.
pub const BUILTIN_SUITES: [(&str, &str); 5] = [
    ("train.toml", include_str!("../suites/train.toml")),
    ("eval.toml", include_str!("../suites/eval.toml")),
    ("disturbed.toml", include_str!("../suites/disturbed.toml")),
    (
        "shape-scale.toml",
        include_str!("../suites/shape-scale.toml"),
    ),
    ("train-tall.toml", include_str!("../suites/train-tall.toml")),
];

/// The folder a built-in suite's includes resolve against (no real folder: a name for the
/// embedded files).
const BUILTIN_DIR: &str = "<built-in>";

/// The embedded text of the built-in suite file `file` (`eval.toml`).
fn builtin_text(file: &str) -> Option<&'static str> {
    BUILTIN_SUITES
        .iter()
        .find(|(f, _)| *f == file)
        .map(|(_, t)| *t)
}

impl Suite {
    /// Reads a suite file (and the files it includes, relative to it).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, CatalogueError> {
        let path = path.as_ref();
        let text = astra_fs::read_text(path).map_err(|reason| CatalogueError::Io {
            path: path.to_path_buf(),
            reason,
        })?;
        Self::parse(&text, &path.display().to_string(), path.parent(), 0)
    }

    /// A suite shipped in `scenarios/suites/` ([`BUILTIN_SUITES`]), by its name (`eval`,
    /// `train`, `disturbed`, `shape-scale`, `train-tall`, with or without `.toml`), from the
    /// text embedded in the program: it needs no file, and its includes are the embedded
    /// suites too.
    ///
    /// ```
    /// let eval = astra_scenarios::Suite::builtin("eval")?;
    /// assert_eq!(eval.splits.len(), 8);
    /// assert!(astra_scenarios::Suite::builtin("evaluation").is_err());
    /// # Ok::<(), astra_scenarios::CatalogueError>(())
    /// ```
    pub fn builtin(name: &str) -> Result<Self, CatalogueError> {
        let file = if name.ends_with(".toml") {
            name.to_string()
        } else {
            format!("{name}.toml")
        };
        let text = builtin_text(&file).ok_or_else(|| CatalogueError::Invalid {
            source_name: "built-in suites".into(),
            entry: format!("\"{name}\""),
            message: format!(
                "no such built-in suite; there are {}",
                BUILTIN_SUITES
                    .iter()
                    .map(|(f, _)| f.trim_end_matches(".toml"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })?;
        Self::parse(
            text,
            &format!("built-in {file}"),
            Some(Path::new(BUILTIN_DIR)),
            0,
        )
    }

    /// The shipped training suite (`scenarios/suites/train.toml`).
    pub fn builtin_train() -> Self {
        Self::builtin("train").expect("the built-in train suite is valid (tested)")
    }

    /// Parses suite TOML; includes resolve against `base_dir`.
    pub fn from_toml_str(
        text: &str,
        source_name: &str,
        base_dir: Option<&Path>,
    ) -> Result<Self, CatalogueError> {
        Self::parse(text, source_name, base_dir, 0)
    }

    fn parse(
        text: &str,
        source_name: &str,
        base_dir: Option<&Path>,
        depth: usize,
    ) -> Result<Self, CatalogueError> {
        let invalid = |entry: String, message: String| CatalogueError::Invalid {
            source_name: source_name.to_string(),
            entry,
            message,
        };
        let raw: RawSuite = toml::from_str(text).map_err(|e| {
            invalid(
                crate::catalogue::toml_entry(text, &e),
                e.message().trim().replace('\n', " "),
            )
        })?;
        let resolve = |p: &PathBuf| match base_dir {
            Some(b) if p.is_relative() => b.join(p),
            _ => p.clone(),
        };
        let catalogue = match &raw.suite.catalogue {
            Some(p) => Catalogue::from_file(resolve(p)).map_err(|e| match e {
                // The suite that names a file it cannot read is named too.
                CatalogueError::Io { path, reason } => invalid(
                    "suite".into(),
                    format!("`catalogue` {}: cannot read it: {reason}", path.display()),
                ),
                e => e,
            })?,
            None => Catalogue::builtin(),
        };
        if raw.suite.max_decision_steps == 0 {
            return Err(invalid(
                "suite".into(),
                "`max_decision_steps` must be at least 1".into(),
            ));
        }
        if !(raw.suite.time_limit_s.is_finite() && raw.suite.time_limit_s > 0.0) {
            return Err(invalid(
                "suite".into(),
                format!(
                    "`time_limit_s` = {}: must be positive",
                    raw.suite.time_limit_s
                ),
            ));
        }
        if let Some(b) = raw.suite.rolling_resistance
            && !(b.is_finite() && b >= 0.0)
        {
            return Err(invalid(
                "suite".into(),
                format!("`rolling_resistance` = {b}: must be a finite length >= 0 (m)"),
            ));
        }
        let mut tasks = Vec::new();
        for inc in &raw.suite.include {
            if depth > 4 {
                return Err(invalid(
                    "suite".into(),
                    "`include`: nested too deeply (a cycle?)".into(),
                ));
            }
            let p = resolve(inc);
            let sub = if let Some(text) = p
                .strip_prefix(BUILTIN_DIR)
                .ok()
                .and_then(|f| builtin_text(&f.to_string_lossy()))
            {
                let name = format!("built-in {}", p.display());
                Self::parse(text, &name, p.parent(), depth + 1)?
            } else {
                let text = astra_fs::read_text(&p).map_err(|reason| {
                    invalid(
                        "suite".into(),
                        format!("`include` {}: cannot read it: {reason}", p.display()),
                    )
                })?;
                Self::parse(&text, &p.display().to_string(), p.parent(), depth + 1)?
            };
            tasks.extend(sub.tasks);
        }
        let mut names: HashSet<String> = tasks.iter().map(|t| t.name.clone()).collect();
        for (i, v) in raw.task.iter().enumerate() {
            let hint = v.get("name").and_then(|n| n.as_str()).unwrap_or("");
            let entry = format!("task[{i}] \"{hint}\"");
            let mut task: Task = v.clone().try_into().map_err(|e: toml::de::Error| {
                invalid(entry.clone(), e.message().trim().replace('\n', " "))
            })?;
            task.difficulty =
                check_task(&catalogue, &task).map_err(|m| invalid(entry.clone(), m))?;
            if !names.insert(task.name.clone()) {
                return Err(invalid(
                    entry,
                    format!("`name`: \"{}\" is used twice", task.name),
                ));
            }
            tasks.push(task);
        }
        let mut splits = Vec::new();
        let mut split_names = HashSet::new();
        for (i, v) in raw.split.iter().enumerate() {
            let hint = v.get("name").and_then(|n| n.as_str()).unwrap_or("");
            let entry = format!("split[{i}] \"{hint}\"");
            let split: Split = v.clone().try_into().map_err(|e: toml::de::Error| {
                invalid(entry.clone(), e.message().trim().replace('\n', " "))
            })?;
            let [lo, hi] = split.distractors;
            if lo > hi || hi > MAX_DISTRACTORS {
                return Err(invalid(
                    entry,
                    format!("`distractors` = [{lo}, {hi}]: need lo <= hi <= {MAX_DISTRACTORS}"),
                ));
            }
            if let Some([lo, hi]) = split.scale {
                let [min, max] = SCALE_RANGE;
                if !(lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max) {
                    return Err(invalid(
                        entry,
                        format!("`scale` = [{lo}, {hi}]: need {min} <= lo <= hi <= {max}"),
                    ));
                }
            }
            if let Some([lo, hi]) = split.stretch {
                let [min, max] = STRETCH_RANGE;
                if !(lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max) {
                    return Err(invalid(
                        entry,
                        format!("`stretch` = [{lo}, {hi}]: need {min} <= lo <= hi <= {max}"),
                    ));
                }
            }
            let range = match &split.disturbance {
                Some(Disturbance::Target { distance }) => Some(("distance", *distance, 0.3, "m")),
                Some(Disturbance::Grasp { speed }) => Some(("speed", *speed, 2.0, "m/s")),
                Some(Disturbance::Arm { force }) => Some(("force", *force, 500.0, "N")),
                None => None,
            };
            if let Some((field, [lo, hi], max, unit)) = range
                && !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= max)
            {
                return Err(invalid(
                    entry,
                    format!(
                        "`disturbance.{field}` = [{lo}, {hi}]: need 0 <= lo <= hi <= {max} ({unit})"
                    ),
                ));
            }
            if !tasks.iter().any(|t| t.group == split.group) {
                return Err(invalid(
                    entry,
                    format!("`group`: no task is in group \"{}\"", split.group),
                ));
            }
            if split.distractor_words == DistractorWords::Tasks
                && hi > 0
                && let Some(t) = tasks
                    .iter()
                    .filter(|t| t.group == split.group)
                    .find(|t| distractor_candidates(&catalogue, &tasks, &split, t).is_empty())
            {
                return Err(invalid(
                    entry,
                    format!(
                        "`distractor_words` = \"tasks\": no object but task \"{}\"'s target \
                         has a kind and a colour the group's tasks name",
                        t.name
                    ),
                ));
            }
            if !split_names.insert(split.name.clone()) {
                return Err(invalid(
                    entry,
                    format!("`name`: \"{}\" is used twice", split.name),
                ));
            }
            splits.push(split);
        }
        Ok(Self {
            name: raw.suite.name,
            source: source_name.to_string(),
            max_decision_steps: raw.suite.max_decision_steps,
            time_limit_s: raw.suite.time_limit_s,
            splits,
            tasks,
            catalogue,
            rolling_resistance: raw.suite.rolling_resistance,
            raise_grasps: raw.suite.raise_grasps,
            collision_model: raw.suite.collision_model,
        })
    }

    /// The robot of this suite's episodes: the built-in Panda with the suite's
    /// [`Suite::collision_model`].
    pub fn robot(&self) -> astra_robots::RobotModel {
        self.collision_model.robot()
    }

    /// A task by name.
    pub fn task(&self, name: &str) -> Option<&Task> {
        self.tasks.iter().find(|t| t.name == name)
    }

    /// A split by name.
    pub fn split(&self, name: &str) -> Option<&Split> {
        self.splits.iter().find(|s| s.name == name)
    }

    /// The split and task an episode of `astra run` runs: the task by name or, without one,
    /// drawn from `seed` among the split's tasks (the suite's, without a split); the split by
    /// name or, without one, the first that runs the task.
    ///
    /// ```
    /// use astra_scenarios::Suite;
    /// let suite = Suite::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/suites/eval.toml"))?;
    /// for seed in 0..20 {
    ///     let (split, task) = suite.resolve(None, Some("unseen_color"), seed)?;
    ///     assert_eq!((split.name.as_str(), task.group.as_str()), ("unseen_color", "unseen_color"));
    /// }
    /// let (split, _) = suite.resolve(Some("green_can_into_blue_bin"), None, 0)?;
    /// assert_eq!(split.name, "unseen_shape");
    /// assert!(suite.resolve(Some("green_can_into_blue_bin"), Some("seen_0"), 0).is_err());
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn resolve(
        &self,
        task: Option<&str>,
        split: Option<&str>,
        seed: u64,
    ) -> Result<(&Split, &Task), ResolveError> {
        let named_split = match split {
            Some(s) => Some(self.split(s).ok_or_else(|| ResolveError::NoSplit {
                suite: self.source.clone(),
                split: s.to_string(),
                splits: self.splits.iter().map(|s| s.name.clone()).collect(),
            })?),
            None => None,
        };
        let task = match task {
            Some(name) => self.task(name).ok_or_else(|| ResolveError::NoTask {
                suite: self.source.clone(),
                task: name.to_string(),
                tasks: self.tasks.iter().map(|t| t.name.clone()).collect(),
            })?,
            None => {
                let pool: Vec<&Task> = match named_split {
                    Some(s) => self.split_tasks(s).collect(),
                    None => self.tasks.iter().collect(),
                };
                if pool.is_empty() {
                    return Err(ResolveError::NoTasks {
                        suite: self.source.clone(),
                    });
                }
                let k = crate::eval::episode_seed(seed, "task", 0) % pool.len() as u64;
                pool[k as usize]
            }
        };
        let split = match named_split {
            Some(s) if s.group != task.group => {
                return Err(ResolveError::WrongGroup {
                    split: s.name.clone(),
                    task: task.name.clone(),
                    group: task.group.clone(),
                });
            }
            Some(s) => s,
            None => self
                .splits
                .iter()
                .find(|s| s.group == task.group)
                .ok_or_else(|| ResolveError::Unrun {
                    suite: self.source.clone(),
                    task: task.name.clone(),
                })?,
        };
        Ok((split, task))
    }

    /// The objects (index into the catalogue's objects, colour) a distractor of `task` in
    /// `split` may be, in catalogue order, under the split's [`DistractorWords`]: never the
    /// target's kind in the target's colour.
    ///
    /// ```
    /// use astra_scenarios::Suite;
    /// let suite = Suite::builtin_train();
    /// let split = suite.split("train").unwrap();
    /// let task = suite.task("red_apple_into_blue_bin").unwrap();
    /// let objects = &suite.catalogue.objects;
    /// let words: Vec<String> = suite
    ///     .distractor_candidates(split, task)
    ///     .iter()
    ///     .map(|(o, c)| format!("{c} {}", objects[*o].name))
    ///     .collect();
    /// assert!(words.contains(&"green apple".to_string()));
    /// assert!(!words.contains(&"red apple".to_string()));
    /// // `purple` and `can` are words only the evaluation's unseen tasks name.
    /// assert!(words.iter().all(|w| !w.contains("purple") && !w.contains("can")));
    /// ```
    pub fn distractor_candidates(&self, split: &Split, task: &Task) -> Vec<(usize, String)> {
        distractor_candidates(&self.catalogue, &self.tasks, split, task)
    }

    /// The tasks a split evaluates.
    pub fn split_tasks<'a>(&'a self, split: &'a Split) -> impl Iterator<Item = &'a Task> + 'a {
        self.tasks.iter().filter(move |t| t.group == split.group)
    }
}

/// Checks a task against the catalogue; returns its difficulty.
fn check_task(catalogue: &Catalogue, task: &Task) -> Result<Difficulty, String> {
    if language::words(&task.name) != [task.name.clone()] {
        return Err(format!(
            "`name`: \"{}\" must be one lower-case word (underscores allowed)",
            task.name
        ));
    }
    let known = |names: Vec<&str>| names.join(", ");
    let o = catalogue.object(&task.target.object).ok_or_else(|| {
        format!(
            "`target.object`: unknown object \"{}\" (catalogue: {})",
            task.target.object,
            known(catalogue.objects.iter().map(|o| o.name.as_str()).collect())
        )
    })?;
    if !o.colors.contains(&task.target.color) {
        return Err(format!(
            "`target.color`: a {} is not \"{}\" in the catalogue (it comes in {})",
            o.name,
            task.target.color,
            o.colors.join(", ")
        ));
    }
    if o.grasp == GraspKind::None {
        return Err(format!(
            "`target.object`: a {} is a distractor only (grasp = \"none\")",
            o.name
        ));
    }
    let width = o.grasp_width(task.target.size).ok_or_else(|| {
        format!(
            "`target.size`: a {:?} {} does not build",
            task.target.size, o.name
        )
    })?;
    if width > MAX_GRASP_WIDTH {
        return Err(format!(
            "`target.size`: a {:?} {} is {:.0} mm across, wider than the hand opens ({:.0} mm)",
            task.target.size,
            o.name,
            width * 1e3,
            MAX_GRASP_WIDTH * 1e3
        ));
    }
    let c = catalogue.container(&task.container.object).ok_or_else(|| {
        format!(
            "`container.object`: unknown container \"{}\" (catalogue: {})",
            task.container.object,
            known(
                catalogue
                    .containers
                    .iter()
                    .map(|c| c.name.as_str())
                    .collect()
            )
        )
    })?;
    if !c.colors.contains(&task.container.color) {
        return Err(format!(
            "`container.color`: a {} is not \"{}\" in the catalogue (it comes in {})",
            c.name,
            task.container.color,
            c.colors.join(", ")
        ));
    }
    Ok(o.difficulty_at(task.target.size))
}

fn distractor_candidates(
    catalogue: &Catalogue,
    tasks: &[Task],
    split: &Split,
    task: &Task,
) -> Vec<(usize, String)> {
    let tasks: Vec<&Task> = tasks.iter().filter(|t| t.group == split.group).collect();
    let kind_named = |kind: &str| tasks.iter().any(|t| t.target.object == kind);
    let color_named = |color: &str| {
        tasks
            .iter()
            .any(|t| t.target.color == color || t.container.color == color)
    };
    let mut out = Vec::new();
    for (i, o) in catalogue.objects.iter().enumerate() {
        if split.distractor_words == DistractorWords::Tasks
            && !(kind_named(&o.name) || o.grasp == GraspKind::None)
        {
            continue;
        }
        for c in &o.colors {
            if o.name == task.target.object && *c == task.target.color {
                continue;
            }
            if split.distractor_words == DistractorWords::Tasks && !color_named(c) {
                continue;
            }
            out.push((i, c.clone()));
        }
    }
    out
}
