//! `astra_mpc._core`: the episode runner of Astra-MPC for Python, one decision per call.
//!
//! The Gymnasium environment (`astra_mpc.AstraPickPlace`, in `python/astra_mpc/env.py`) is a
//! thin Python layer over [`Core`]: it turns the plain lists this module returns into numpy
//! arrays and declares the spaces. Every decision runs in Rust exactly as `astra run` runs
//! it ([`astra_scenarios::episode::Episode::step`]: the planner, the 1 kHz executor with the
//! Controller in the loop, the simulator), so an episode stepped from Python with the
//! expert's keyposes is the episode `astra run SUITE --split S --seed N` prints.

use std::path::Path;
use std::sync::OnceLock;
use std::time::Instant;

use astra_physics::{Camera, Sim};
use astra_robots::RobotModel;
use astra_scenarios::dataset::{OBJECT_FEATURES, PROPRIO_FEATURES, object_tokens, proprio};
use astra_scenarios::episode::Policy;
use astra_scenarios::episode::{Episode, EpisodeParams, Outcome};
use astra_scenarios::eval::setup_task;
use astra_scenarios::expert::{Expert, ExpertOptions};
use astra_scenarios::language::{self, PAD, Tokenizer};
use astra_scenarios::{ACTION_DIMS, ACTION_NAMES, ActionSpace, Bins, Keypose, Suite};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

/// The built-in Panda, loaded once per process (episodes borrow it).
fn model() -> &'static RobotModel {
    static MODEL: OnceLock<RobotModel> = OnceLock::new();
    MODEL.get_or_init(astra_robots::panda)
}

/// A suite by file path, or by built-in name when no such file exists.
fn load_suite(suite: &str) -> PyResult<Suite> {
    if Path::new(suite).is_file() {
        return Suite::from_file(suite).map_err(|e| PyValueError::new_err(e.to_string()));
    }
    Suite::builtin(suite)
        .map_err(|e| PyValueError::new_err(format!("suite {suite:?}: no such file, and {e}")))
}

/// The continuous action's position bounds (m, base frame): the Panda's reach with room to
/// spare (its TCP reaches about 0.86 m from the shoulder, 0.33 m over the base), so that any
/// keypose the expert gives, a retreat over a tall object or a regrasp where a knocked target
/// lies, is inside; what is out of reach fails to plan (`planning_failed`).
const REACH_LO: [f64; 3] = [-1.0, -1.0, -0.3];
const REACH_HI: [f64; 3] = [1.0, 1.0, 1.3];

/// An episode in progress.
struct Running {
    episode: Episode<'static>,
    expert: Expert,
    /// Whether every keypose executed so far was the expert's own proposal: then its next
    /// proposal comes from its stage machine (what `astra run` does), else from its stateless
    /// labeller ([`Expert::label`]).
    scripted: bool,
    /// The expert's proposal for the current decision, once asked.
    proposal: Option<Keypose>,
    /// The objects' body names in observation order: a permutation of the drawn objects fixed
    /// at reset (the draw lists the target first; a policy must find it from the prompt). An
    /// object gone from the simulation keeps its slot, masked.
    slots: Vec<String>,
}

/// The suite's episodes for Python: `reset(seed)` draws one, `step_*` carries out a decision.
#[pyclass(unsendable, module = "astra_mpc._core")]
pub struct Core {
    suite: Suite,
    split: Option<String>,
    task: Option<String>,
    vocab: Tokenizer,
    space: ActionSpace,
    camera: Camera,
    max_objects: usize,
    max_prompt: usize,
    /// The longest prompt of the suite, in characters.
    max_prompt_chars: usize,
    /// The wall time of the last decision's Rust step (s).
    last_step_wall_s: f64,
    running: Option<Running>,
}

fn not_reset() -> PyErr {
    PyRuntimeError::new_err("no episode: call reset() first")
}

impl Core {
    fn running(&self) -> PyResult<&Running> {
        self.running.as_ref().ok_or_else(not_reset)
    }

    /// The continuous action's bounds: the arm's reach ([`REACH_LO`], [`REACH_HI`]),
    /// `[-π, π]` for the angles, `[0, 1]` for the gripper.
    fn bounds(&self) -> ([f64; ACTION_DIMS], [f64; ACTION_DIMS]) {
        let pi = std::f64::consts::PI;
        let [x0, y0, z0] = REACH_LO;
        let [x1, y1, z1] = REACH_HI;
        (
            [x0, y0, z0, -pi, -pi, -pi, 0.0],
            [x1, y1, z1, pi, pi, pi, 1.0],
        )
    }

    /// The expert's proposal for the current decision (asked once per decision).
    fn proposal(&mut self) -> PyResult<Keypose> {
        let r = self.running.as_mut().ok_or_else(not_reset)?;
        if r.episode.is_over() {
            return Err(PyRuntimeError::new_err(
                "the episode is over: call reset() to start another",
            ));
        }
        if let Some(k) = &r.proposal {
            return Ok(k.clone());
        }
        let obs = r.episode.observation();
        let k = if r.scripted {
            r.expert.act(r.episode.steps(), obs)
        } else {
            r.expert.label(obs, r.episode.steps())
        }
        .map_err(|e| PyRuntimeError::new_err(format!("the expert has no keypose: {e}")))?;
        r.proposal = Some(k.clone());
        Ok(k)
    }

    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = self.running()?;
        let obs = r.episode.observation();
        let d = PyDict::new(py);
        d.set_item("proprio", proprio(obs))?;
        let tokens = object_tokens(obs, &self.vocab, &self.suite.catalogue);
        let features = OBJECT_FEATURES.len();
        let mut objects = vec![0.0; self.max_objects * features];
        let mut mask = vec![0_i64; self.max_objects];
        for (o, t) in obs.objects.iter().zip(&tokens) {
            if let Some(i) = r.slots.iter().position(|n| *n == o.name)
                && i < self.max_objects
            {
                objects[i * features..(i + 1) * features].copy_from_slice(t);
                mask[i] = 1;
            }
        }
        d.set_item("objects", objects)?;
        d.set_item("object_mask", mask)?;
        let prompt = &r.episode.setup().prompt;
        let mut ids = self.vocab.encode(prompt);
        ids.resize(self.max_prompt, PAD);
        d.set_item("prompt_tokens", ids)?;
        d.set_item("prompt", prompt)?;
        Ok(d)
    }

    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = self.running()?;
        let e = &r.episode;
        let setup = e.setup();
        let obs = e.observation();
        let d = PyDict::new(py);
        d.set_item("task", &setup.task.name)?;
        d.set_item("split", &setup.split)?;
        d.set_item("seed", setup.seed)?;
        d.set_item("target", &setup.target)?;
        d.set_item("container", &setup.container)?;
        // The slots' words (the drawn labels', so an object gone from the view keeps them).
        let words: Vec<String> = r
            .slots
            .iter()
            .map(|n| {
                setup
                    .labels
                    .iter()
                    .find(|l| l.name == *n)
                    .map(|l| l.words())
                    .unwrap_or_default()
            })
            .collect();
        d.set_item("objects", words)?;
        d.set_item(
            "target_index",
            r.slots.iter().position(|n| *n == setup.target),
        )?;
        d.set_item(
            "container_index",
            r.slots.iter().position(|n| *n == setup.container),
        )?;
        d.set_item("decisions", e.steps().len())?;
        d.set_item("grasp_attempts", e.grasp_attempts())?;
        d.set_item("grasped", obs.grasped)?;
        d.set_item("held", obs.held.clone())?;
        d.set_item("success", e.succeeded())?;
        d.set_item("sim_time_s", obs.time)?;
        let last = e.steps().last().map(|s| &s.outcome);
        d.set_item("outcome", last.map(Outcome::kind))?;
        d.set_item("outcome_detail", last.and_then(Outcome::detail))?;
        d.set_item(
            "planning_failure",
            last.and_then(|o| match o {
                Outcome::PlanningFailed(m) => Some(m.as_str()),
                _ => None,
            }),
        )?;
        d.set_item("failure", if e.succeeded() { None } else { e.limit() })?;
        Ok(d)
    }

    /// Carries out `keypose` (`proposed`: it is the expert's proposal); the Gymnasium step
    /// tuple, with plain lists for arrays.
    fn execute<'py>(
        &mut self,
        py: Python<'py>,
        keypose: Keypose,
        proposed: bool,
    ) -> PyResult<StepTuple<'py>> {
        let r = self.running.as_mut().ok_or_else(not_reset)?;
        if r.episode.is_over() {
            return Err(PyRuntimeError::new_err(
                "the episode is over: call reset() to start another",
            ));
        }
        r.scripted &= proposed;
        r.proposal = None;
        let wall = Instant::now();
        if let Err(e) = r.episode.step(keypose, None, &mut |_: &mut Sim| {}) {
            // The simulation may have moved on without the record: the episode cannot go on.
            self.running = None;
            return Err(PyRuntimeError::new_err(format!(
                "{e}; the episode is abandoned: call reset()"
            )));
        }
        self.last_step_wall_s = wall.elapsed().as_secs_f64();
        let r = self.running.as_ref().ok_or_else(not_reset)?;
        let terminated = r.episode.succeeded();
        let truncated = !terminated && r.episode.is_over();
        let reward = if terminated { 1.0 } else { 0.0 };
        Ok((
            self.observation(py)?,
            reward,
            terminated,
            truncated,
            self.info(py)?,
        ))
    }
}

/// `(observation, reward, terminated, truncated, info)`.
type StepTuple<'py> = (Bound<'py, PyDict>, f64, bool, bool, Bound<'py, PyDict>);

#[pymethods]
impl Core {
    /// `suite`: a suite file, or a built-in suite's name (`eval`, `train`, `disturbed`,
    /// `shape-scale`, `train-tall`). `split` and `task` restrict the draw as `astra run --split --task` do.
    /// `width` × `height`: the camera image of `render()`.
    #[new]
    #[pyo3(signature = (suite, split=None, task=None, width=320, height=240))]
    fn new(
        suite: &str,
        split: Option<String>,
        task: Option<String>,
        width: u32,
        height: u32,
    ) -> PyResult<Self> {
        let suite = load_suite(suite)?;
        // An unknown split or task, or one outside the split, fails here rather than at reset.
        suite
            .resolve(task.as_deref(), split.as_deref(), 0)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        if !(1..=4096).contains(&width) || !(1..=4096).contains(&height) {
            return Err(PyValueError::new_err(format!(
                "render size {width}x{height}: width and height must be 1 to 4096 pixels"
            )));
        }
        let vocab = language::vocabulary(&suite.catalogue);
        let max_objects = 2 + suite
            .splits
            .iter()
            .map(|s| s.distractors[1])
            .max()
            .unwrap_or(0);
        let prompts: Vec<String> = suite
            .tasks
            .iter()
            .flat_map(|t| (0..language::TEMPLATES.len()).map(move |k| t.prompt(k)))
            .collect();
        let max_prompt = prompts
            .iter()
            .map(|p| vocab.encode(p).len())
            .max()
            .unwrap_or(0);
        let max_prompt_chars = prompts.iter().map(|p| p.chars().count()).max().unwrap_or(0);
        Ok(Self {
            suite,
            split,
            task,
            vocab,
            space: ActionSpace::default(),
            camera: Camera::tabletop(width, height),
            max_objects,
            max_prompt,
            max_prompt_chars,
            last_step_wall_s: 0.0,
            running: None,
        })
    }

    /// Starts the episode of `seed` (the one `astra run SUITE --split S --seed N` runs);
    /// `(observation, info)`.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let (split, task) = self
            .suite
            .resolve(self.task.as_deref(), self.split.as_deref(), seed)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let (setup, interior) = setup_task(&self.suite, split, task, seed)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let params = EpisodeParams::of(&self.suite);
        let episode = Episode::new(model(), setup, interior, &params)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        // The CLI's expert for `astra run --seed N`.
        let mut expert = Expert::new(
            self.suite.catalogue.clone(),
            ExpertOptions {
                seed,
                ..ExpertOptions::default()
            },
        );
        expert.reset(&episode.setup().prompt, episode.observation());
        let mut slots: Vec<String> = episode
            .setup()
            .labels
            .iter()
            .map(|l| l.name.clone())
            .collect();
        {
            use rand::SeedableRng;
            use rand::seq::SliceRandom;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                astra_scenarios::eval::episode_seed(seed, "object order", 0),
            );
            slots.shuffle(&mut rng);
        }
        self.running = Some(Running {
            episode,
            expert,
            scripted: true,
            proposal: None,
            slots,
        });
        Ok((self.observation(py)?, self.info(py)?))
    }

    /// Carries out the continuous keypose `action` (x, y, z in m in the robot's base frame,
    /// roll, pitch, yaw in rad with `R = Rz(yaw)·Ry(pitch)·Rx(roll)`, gripper: below 0.5
    /// closes, else opens). Values outside the bounds (`action_bounds()`: the arm's reach,
    /// the angles' range) are an error.
    fn step_continuous<'py>(
        &mut self,
        py: Python<'py>,
        action: Vec<f64>,
    ) -> PyResult<StepTuple<'py>> {
        if action.len() != ACTION_DIMS {
            return Err(PyValueError::new_err(format!(
                "the action has {} values; a keypose has {ACTION_DIMS}: {}",
                action.len(),
                ACTION_NAMES.join(", ")
            )));
        }
        let (lo, hi) = self.bounds();
        for (d, v) in action.iter().enumerate() {
            if !v.is_finite() {
                return Err(PyValueError::new_err(format!(
                    "action {} = {v} is not finite",
                    ACTION_NAMES[d]
                )));
            }
            if *v < lo[d] || *v > hi[d] {
                return Err(PyValueError::new_err(format!(
                    "action {} = {v} is outside [{}, {}]",
                    ACTION_NAMES[d], lo[d], hi[d]
                )));
            }
        }
        // The expert's own proposal runs bit for bit (its values went through Euler angles).
        let proposal = self.running()?.proposal.clone();
        let (keypose, proposed) = match proposal {
            Some(p) if p.values()[..] == action[..] => (p, true),
            _ => {
                let mut v = [0.0; ACTION_DIMS];
                v.copy_from_slice(&action);
                (Keypose::from_values(&v), false)
            }
        };
        self.execute(py, keypose, proposed)
    }

    /// Carries out the discrete keypose `action`: one bin per dimension (`action_bins()`), each
    /// at its bin's centre. A bin out of range is an error.
    fn step_bins<'py>(&mut self, py: Python<'py>, action: Vec<i64>) -> PyResult<StepTuple<'py>> {
        if action.len() != ACTION_DIMS {
            return Err(PyValueError::new_err(format!(
                "the action has {} bins; a keypose has {ACTION_DIMS}: {}",
                action.len(),
                ACTION_NAMES.join(", ")
            )));
        }
        let counts = self.space.bins();
        let mut bins: Bins = [0; ACTION_DIMS];
        for d in 0..ACTION_DIMS {
            bins[d] = usize::try_from(action[d])
                .ok()
                .filter(|b| *b < counts[d])
                .ok_or_else(|| {
                    PyValueError::new_err(format!(
                        "action {} = {}: bins run from 0 to {}",
                        ACTION_NAMES[d],
                        action[d],
                        counts[d] - 1
                    ))
                })?;
        }
        let keypose = self
            .space
            .continuous(&bins)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let proposed = match &self.running()?.proposal {
            Some(p) => self.space.discretise(p).is_ok_and(|b| b == bins),
            None => false,
        };
        self.execute(py, keypose, proposed)
    }

    /// The scripted expert's keypose for the current decision, continuous (see
    /// `step_continuous`). While every executed keypose was the expert's own, its script's
    /// next keypose (stepping these gives `astra run --policy expert`'s episode); after another
    /// actor's keypose, the expert's label of the observation (what DAgger trains on). Asking
    /// twice gives the same answer.
    fn expert_continuous(&mut self) -> PyResult<Vec<f64>> {
        Ok(self.proposal()?.values().to_vec())
    }

    /// The episode's record so far as JSON text, the schema `astra run --json` prints (its
    /// `policy`: `expert` while every executed keypose was the expert's own, else `python`).
    fn record(&self) -> PyResult<String> {
        let r = self.running()?;
        let policy = if r.scripted { "expert" } else { "python" };
        let json = astra_scenarios::results::record_json(&r.episode.record(None), policy);
        Ok(json.to_string())
    }

    /// The same as bins (`step_bins`; a position outside the bins' workspace box goes to the
    /// nearest bin, and the bin's centre is what executes, so the episode is near, not equal
    /// to, `astra run`'s).
    fn expert_bins(&mut self) -> PyResult<Vec<usize>> {
        let k = self.proposal()?;
        let bins = self
            .space
            .discretise(&k)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(bins.to_vec())
    }

    /// The camera image now: `(rgb bytes, height, width)`, row-major RGB.
    fn render<'py>(&mut self, py: Python<'py>) -> PyResult<(Bound<'py, PyBytes>, u32, u32)> {
        let r = self.running.as_ref().ok_or_else(not_reset)?;
        let frame = r.episode.sim().render(&self.camera);
        Ok((PyBytes::new(py, &frame.rgb), frame.height, frame.width))
    }

    /// The continuous action's `(low, high)` bounds.
    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let (lo, hi) = self.bounds();
        (lo.to_vec(), hi.to_vec())
    }

    /// Bins per action dimension.
    fn action_bins(&self) -> Vec<usize> {
        self.space.bins().to_vec()
    }

    /// Names of the action dimensions.
    #[staticmethod]
    fn action_names() -> Vec<&'static str> {
        ACTION_NAMES.to_vec()
    }

    /// Names of the proprioception features.
    #[staticmethod]
    fn proprio_features() -> Vec<&'static str> {
        PROPRIO_FEATURES.to_vec()
    }

    /// Names of an object token's features.
    #[staticmethod]
    fn object_features() -> Vec<&'static str> {
        OBJECT_FEATURES.to_vec()
    }

    /// Object tokens in an observation, at most (the target, the container and the most
    /// distractors of any split).
    #[getter]
    fn max_objects(&self) -> usize {
        self.max_objects
    }

    /// Prompt tokens in an observation (the longest prompt of the suite; shorter ones are
    /// padded with 0).
    #[getter]
    fn max_prompt(&self) -> usize {
        self.max_prompt
    }

    /// The wall time (s) of the last decision inside Rust (planning, executing, observing):
    /// what a step costs without the binding.
    #[getter]
    fn last_step_wall_s(&self) -> f64 {
        self.last_step_wall_s
    }

    /// The longest prompt of the suite, in characters.
    #[getter]
    fn max_prompt_chars(&self) -> usize {
        self.max_prompt_chars
    }

    /// The vocabulary: token id → word.
    fn vocabulary(&self) -> Vec<String> {
        self.vocab.words().to_vec()
    }

    /// The suite's name.
    #[getter]
    fn suite_name(&self) -> &str {
        &self.suite.name
    }

    /// The names of the suite's splits.
    fn splits(&self) -> Vec<String> {
        self.suite.splits.iter().map(|s| s.name.clone()).collect()
    }

    /// Decisions per episode, at most.
    #[getter]
    fn max_decisions(&self) -> usize {
        self.suite.max_decision_steps
    }

    /// The render size `(height, width)`.
    #[getter]
    fn render_shape(&self) -> (u32, u32) {
        (self.camera.height, self.camera.width)
    }
}

/// The module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Core>()?;
    Ok(())
}
