//! Episodes you can watch: camera frames of an episode with what the policy decided drawn on
//! them, and a page that shows a set of such GIFs in a grid (`astra run --render`, `astra eval
//! --render-failures DIR`).
//!
//! The overlay is drawn after the episode from its record, so it says what each decision
//! turned out to be: a dark band across the top with the decision number, the keypose (x, y,
//! z in metres, yaw in degrees, the gripper command) and how the motion ended, and, on the
//! frames held at the end, the episode's verdict with its failure cause
//! ([`crate::eval::classify`]).

use std::fmt::Write as _;
use std::path::Path;

use astra_physics::{Camera, Frame, Sim};
use astra_raster::Image;

use crate::action::Gripper;
use crate::episode::Policy;
use crate::episode::{EpisodeRecord, Outcome};
use crate::eval::{EvalError, classify, run_task};
use crate::suite::{Split, Suite, Task};

/// Simulation steps between two frames: 100 (10 frames per simulated second at 1 ms).
pub const FRAME_EVERY_STEPS: u64 = 100;
/// How many times the last frame is repeated (with the verdict) at the end of a GIF.
pub const HOLD_FRAMES: usize = 15;
/// Font scale of the overlay (each font pixel `SCALE` × `SCALE`).
const SCALE: usize = 2;

/// Frames of an episode with the simulated time of each (s).
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The frames, in order.
    pub frames: Vec<Frame>,
    /// The simulated time of each frame.
    pub times: Vec<f64>,
}

impl Recording {
    /// A frame of `sim` from `camera` every [`FRAME_EVERY_STEPS`] steps: the `on_step` of
    /// [`crate::episode::run_episode`].
    pub fn capture(&mut self, sim: &mut Sim, camera: &Camera) {
        if sim.steps().is_multiple_of(FRAME_EVERY_STEPS) {
            self.times.push(sim.time());
            self.frames.push(sim.render(camera));
        }
    }
}

/// Runs one episode as [`run_task`] does, recording frames from `camera`.
pub fn record_task(
    model: &astra_robots::RobotModel,
    suite: &Suite,
    split: &Split,
    task: &Task,
    seed: u64,
    policy: &mut dyn Policy,
    camera: &Camera,
) -> Result<(EpisodeRecord, Recording), EvalError> {
    let mut recording = Recording::default();
    let record = run_task(model, suite, split, task, seed, policy, &mut |s| {
        recording.capture(s, camera)
    })?;
    Ok((record, recording))
}

/// The text of decision `k` (0-based) of `record`: number, keypose, gripper.
fn decision_line(record: &EpisodeRecord, k: usize, max_decisions: usize) -> String {
    let step = &record.steps[k];
    let t = step.action.pose.translation.vector;
    let (_, _, yaw) = step.action.pose.rotation.euler_angles();
    let gripper = match step.action.gripper {
        Gripper::Close => "CLOSE",
        Gripper::Open => "OPEN",
    };
    format!(
        "D{}/{} {gripper} X{:.2} Y{:.2} Z{:.2} YAW{:.0}",
        k + 1,
        max_decisions,
        t.x,
        t.y,
        t.z,
        yaw.to_degrees()
    )
}

/// How decision `k`'s motion ended, in a few words.
fn outcome_line(outcome: &Outcome) -> String {
    match outcome {
        Outcome::Reached => "REACHED".into(),
        Outcome::PlanningFailed(m) => format!("NO PLAN: {m}"),
        Outcome::Preempted => "DROPPED, ARM STOPPED".into(),
        Outcome::TimedOut => "TIME LIMIT".into(),
        Outcome::Stopped(m) => format!("SAFE STOP: {m}"),
        Outcome::Interrupted(m) => format!("RE-DECIDED: {m}"),
    }
}

/// The episode's verdict: success, or the failure cause and the runner's reason.
pub fn verdict(record: &EpisodeRecord) -> String {
    if record.success {
        return "SUCCESS".into();
    }
    let cause = classify(record).map_or("failure", |c| c.name());
    format!("FAILURE: {cause}")
}

/// Draws the overlay of `record` onto its frames (`times` gives each frame's simulated
/// time) and appends [`HOLD_FRAMES`] copies of the last frame with the verdict.
/// `max_decisions` is the suite's decision budget (printed as `D3/20`).
pub fn annotate(recording: &mut Recording, record: &EpisodeRecord, max_decisions: usize) {
    let Recording { frames, times } = recording;
    if let Some(last) = frames.last().cloned() {
        let t = times.last().copied().unwrap_or(0.0);
        for _ in 0..HOLD_FRAMES {
            frames.push(last.clone());
            times.push(t + 1e-9);
        }
    }
    let held_from = frames.len().saturating_sub(HOLD_FRAMES);
    for (i, (frame, &t)) in frames.iter_mut().zip(times.iter()).enumerate() {
        // The decision active at `t`: the last one taken at or before it.
        let k = record
            .steps
            .iter()
            .rposition(|s| s.observation.time <= t + 1e-9);
        let mut lines: Vec<String> = Vec::new();
        match k {
            Some(k) => {
                lines.push(decision_line(record, k, max_decisions));
                lines.push(outcome_line(&record.steps[k].outcome));
            }
            None => lines.push("SETTLING".into()),
        }
        if i >= held_from {
            lines.push(verdict(record));
        }
        let verdict = (i >= held_from).then_some(record.success);
        draw_band(frame, &lines, verdict);
    }
}

/// A dark band at the top of `frame` with `lines` in white, the last in green (`verdict`
/// `Some(true)`: a success) or red (`Some(false)`) when it is the verdict.
fn draw_band(frame: &mut Frame, lines: &[String], verdict: Option<bool>) {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let Some(mut image) = Image::new(&mut frame.rgb, w, h) else {
        return;
    };
    let line_h = (astra_raster::GLYPH_H + 2) * SCALE;
    image.fill(0, 0, w, line_h * lines.len() + SCALE, [20, 20, 28]);
    for (n, line) in lines.iter().enumerate() {
        let color = match verdict {
            Some(true) if n + 1 == lines.len() => [90, 220, 90],
            Some(false) if n + 1 == lines.len() => [240, 90, 80],
            _ => [240, 240, 240],
        };
        // Capitals throughout: the font's own `e` is an exponent's.
        image.text(
            SCALE as i64,
            (SCALE + n * line_h) as i64,
            &line.to_uppercase(),
            SCALE,
            color,
        );
    }
}

/// The file name of an episode's GIF: `SPLIT-TASK-SEED.gif`, with anything but letters,
/// digits, `_` and `-` replaced by `_`.
pub fn gif_name(split: &str, task: &str, seed: u64) -> String {
    let clean = |s: &str| -> String {
        s.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect()
    };
    format!("{}-{}-{seed}.gif", clean(split), clean(task))
}

/// One GIF of a gallery page.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// The GIF's file name, relative to the page.
    pub file: String,
    /// Split, task and episode seed.
    pub split: String,
    /// The task's name.
    pub task: String,
    /// The episode's seed.
    pub seed: u64,
    /// The prompt.
    pub prompt: String,
    /// The verdict ([`verdict`]).
    pub verdict: String,
    /// The runner's reason for the failure, if any.
    pub failure: Option<String>,
    /// The command that replays it.
    pub command: String,
    /// Set when the recorded replay did not end as the evaluated episode did: how.
    pub mismatch: Option<String>,
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The gallery page: `title`, then one figure per entry (the GIF at twice its size, pixels
/// kept sharp, and a caption with split, task, seed, verdict, prompt, reason and the command
/// that replays it).
pub fn index_html(title: &str, entries: &[Entry]) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{t}</title>\n<style>\nbody {{ font-family: sans-serif; margin: 1em; background: #fafafa; }}\n.grid {{ display: grid; grid-template-columns: repeat(auto-fill, minmax(660px, 1fr)); gap: 1em; }}\nfigure {{ margin: 0; background: #fff; padding: 8px; border: 1px solid #ddd; }}\nimg {{ width: 640px; height: 480px; image-rendering: pixelated; display: block; }}\nfigcaption {{ font-size: 13px; margin-top: 6px; }}\n.cause {{ font-weight: bold; color: #b02020; }}\n.mismatch {{ color: #a06000; }}\ncode {{ font-size: 12px; word-break: break-all; }}\n</style>\n</head>\n<body>\n<h1>{t}</h1>\n<p>{n} episode(s)</p>\n<div class=\"grid\">\n",
        t = escape(title),
        n = entries.len()
    );
    for e in entries {
        let _ = write!(
            s,
            "<figure>\n<img src=\"{file}\" alt=\"{split} {task} seed {seed}\">\n<figcaption><span class=\"cause\">{verdict}</span> · {split} · {task} · seed {seed}<br>\u{201c}{prompt}\u{201d}",
            file = escape(&e.file),
            split = escape(&e.split),
            task = escape(&e.task),
            seed = e.seed,
            verdict = escape(&e.verdict),
            prompt = escape(&e.prompt),
        );
        if let Some(f) = &e.failure {
            let _ = write!(s, "<br>{}", escape(f));
        }
        if let Some(m) = &e.mismatch {
            let _ = write!(
                s,
                "<br><span class=\"mismatch\">replay differs: {}</span>",
                escape(m)
            );
        }
        let _ = write!(
            s,
            "<br><code>{}</code></figcaption>\n</figure>\n",
            escape(&e.command)
        );
    }
    s.push_str("</div>\n</body>\n</html>\n");
    s
}

/// Writes `index.html` for `entries` into `dir` (atomically).
pub fn write_index(dir: &Path, title: &str, entries: &[Entry]) -> std::io::Result<()> {
    astra_fs::write_atomic(
        &dir.join("index.html"),
        index_html(title, entries).as_bytes(),
    )
}
