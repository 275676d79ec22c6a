//! Command-line parsing and dispatch. Domain logic lives in the workspace crates; this module
//! only reads arguments, calls them and formats the results.

#[cfg(feature = "physics")]
mod episode;
#[cfg(feature = "lerobot")]
mod export;
#[cfg(feature = "physics")]
mod generate;
mod ik;
mod plan;
#[cfg(feature = "policy")]
mod policy;
#[cfg(any(feature = "physics", feature = "policy"))]
mod progress;
#[cfg(feature = "physics")]
mod report;
mod robot;
#[cfg(feature = "physics")]
mod sim;
mod table;

use clap::{Parser, Subcommand};

/// Astra-MPC: a learned keypose policy with an optimisation layer (QP inverse kinematics,
/// collision checking, jerk-limited trajectories) for a simulated Franka Panda.
#[derive(Debug, Parser)]
#[command(name = "astra", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Inspect a robot: its description, forward kinematics and Jacobians.
    #[command(subcommand)]
    Robot(robot::RobotCommand),
    /// Plan a collision-free, jerk-limited motion in a scene from a start configuration to a
    /// goal pose or configuration; print a summary, or the trajectory sampled every --dt as
    /// JSON (`{"joint_names","duration","dt","plan_time_s","samples":[{"t","q","qd","qdd"}]}`).
    /// An infeasible goal exits non-zero with the reason.
    Plan(plan::PlanArgs),
    /// Check a sampled trajectory file (the format `astra plan` writes) against the robot's
    /// limits and a scene: every limit violation and collision, with times. Exits non-zero
    /// when there is any.
    CheckTrajectory(plan::CheckArgs),
    /// Simulate a scene in rapier3d from its start configuration, executing a trajectory file
    /// (as `astra plan --out` writes) when given and then holding its last point; print a
    /// summary, or with --json `{"sim_time_s","steps","wall_time_s","max_tracking_error_rad",
    /// "final":{"q","gripper_width","objects":{"NAME":{"position","quaternion_xyzw"}}}}`.
    #[cfg(feature = "physics")]
    Sim(sim::SimArgs),
    /// Run one episode of a task suite with a policy: observe, decide a keypose, plan, execute
    /// in the simulator, until the target rests in the container, the decisions run out or
    /// time is up. Prints the decisions, or with --json the episode record (`success`,
    /// `decision_steps`, `grasp_attempts`, `regrasps`, `sim_time_s`, `wall_time_s`, `steps`).
    #[cfg(feature = "physics")]
    Run(episode::RunArgs),
    /// Evaluate a policy over a suite's splits: N episodes per split (in parallel), success
    /// rates with Wilson 95% intervals, as a table or JSON (`{"policy","splits":{NAME:{"episodes",
    /// "successes","success_rate","ci95"}},"overall":{..}}`); --shard I/N and --merge split
    /// the work for batch schedulers.
    #[cfg(feature = "physics")]
    Eval(episode::EvalArgs),
    /// Generate expert demonstrations of a suite's tasks (in parallel, with grasp noise so
    /// they contain failed grasps and regrasps) as a dataset folder: dataset.json, vocab.txt,
    /// episodes/NNNNNN.json (prompt tokens, per-step object tokens, proprioception and action
    /// bins, outcome) and a summary per shard. The same seed gives byte-identical files.
    #[cfg(feature = "physics")]
    Generate(generate::GenerateArgs),
    /// The paper's tables from a folder of evaluation results (each `astra eval --json` file a
    /// row): success by split with Wilson 95% intervals, by the target's difficulty, regrasps
    /// and failures by cause, as Markdown (for BENCHMARKS.md) or --json; rows run with another
    /// episode count per cell, suite (path or content) or seed are flagged.
    #[cfg(feature = "physics")]
    Report(report::ReportArgs),
    /// Export a dataset (`astra generate`) in another project's format: `lerobot` writes a
    /// LeRobot v3.0 dataset (state-only parquet) that `LeRobotDataset(repo_id, root=OUT)`
    /// loads.
    #[cfg(feature = "lerobot")]
    #[command(subcommand)]
    Export(export::ExportCommand),
    /// Inspect the Astra policy: its attention matrices and model configurations.
    #[cfg(feature = "policy")]
    #[command(subcommand)]
    Policy(policy::PolicyCommand),
    /// Train Astra on a demonstration dataset (`astra generate`) or synthetic trajectories:
    /// AdamW with warm-up and cosine decay, checkpoints (safetensors + JSON config) in
    /// OUT/last and OUT/best, metrics as JSON lines, a PNG of the curves; --resume continues.
    #[cfg(feature = "policy")]
    Train(policy::TrainArgs),
}

/// Writes `text` to standard output. A closed pipe (`astra ... | head`) is reported as
/// [`std::io::ErrorKind::BrokenPipe`], which `main` treats as a normal end.
pub fn emit(text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()
}

/// The longest line [`InputLines`] reads (bytes, newline included): a configuration or a pose
/// is a few hundred bytes; a stream that gives more without a newline (a device writing one
/// endless line) is an error, not a growing buffer.
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// The lines of `--q-file` / `--pose-file` (`-`: standard input), read one at a time as they
/// arrive (a FIFO or a pipe is answered line by line), each at most [`MAX_LINE_BYTES`].
pub struct InputLines {
    reader: Box<dyn std::io::BufRead>,
    name: String,
    number: usize,
    line: String,
}

impl InputLines {
    /// Opens `file` (`-`: standard input).
    pub fn open(file: &std::path::Path) -> anyhow::Result<Self> {
        use anyhow::Context;
        let (reader, name): (Box<dyn std::io::BufRead>, String) = if file.as_os_str() == "-" {
            (Box::new(std::io::stdin().lock()), "<stdin>".to_string())
        } else {
            let f =
                std::fs::File::open(file).with_context(|| format!("opening {}", file.display()))?;
            (
                Box::new(std::io::BufReader::new(f)),
                file.display().to_string(),
            )
        };
        Ok(Self {
            reader,
            name,
            number: 0,
            line: String::new(),
        })
    }

    /// The name errors report the input by (the path, or `<stdin>`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The next line that is not blank, trimmed, with its number (from 1, blank lines
    /// counted); `None` at the end. A line longer than [`MAX_LINE_BYTES`] or not UTF-8 is an
    /// error naming the input and the line.
    pub fn next_line(&mut self) -> anyhow::Result<Option<(usize, &str)>> {
        use anyhow::Context;
        use std::io::{BufRead, Read};
        let range = loop {
            let mut bytes = std::mem::take(&mut self.line).into_bytes();
            bytes.clear();
            let limit = MAX_LINE_BYTES as u64 + 1;
            let n = (&mut self.reader)
                .take(limit)
                .read_until(b'\n', &mut bytes)
                .with_context(|| format!("reading {}", self.name))?;
            if n == 0 {
                return Ok(None);
            }
            self.number += 1;
            if bytes.len() > MAX_LINE_BYTES && bytes.last() != Some(&b'\n') {
                anyhow::bail!(
                    "{}:{}: a line longer than {MAX_LINE_BYTES} bytes (no newline within them); \
                     every line is one configuration or pose",
                    self.name,
                    self.number
                );
            }
            self.line = String::from_utf8(bytes).map_err(|e| {
                anyhow::anyhow!(
                    "{}:{}: not UTF-8 text (byte {})",
                    self.name,
                    self.number,
                    e.utf8_error().valid_up_to() + 1
                )
            })?;
            let trimmed = self.line.trim();
            if !trimmed.is_empty() {
                let start = self.line.len() - self.line.trim_start().len();
                break start..start + trimmed.len();
            }
        };
        // The trimmed text's bounds are character boundaries.
        Ok(Some((self.number, &self.line[range])))
    }
}

/// Whether an error is a closed standard output.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Robot(cmd) => robot::run(cmd),
        Command::Plan(args) => plan::run_plan(args),
        Command::CheckTrajectory(args) => plan::run_check(args),
        #[cfg(feature = "physics")]
        Command::Sim(args) => sim::run(args),
        #[cfg(feature = "physics")]
        Command::Run(args) => episode::run(args),
        #[cfg(feature = "physics")]
        Command::Eval(args) => episode::eval(args),
        #[cfg(feature = "physics")]
        Command::Generate(args) => generate::run(args),
        #[cfg(feature = "physics")]
        Command::Report(args) => report::run(args),
        #[cfg(feature = "lerobot")]
        Command::Export(cmd) => export::run(cmd),
        #[cfg(feature = "policy")]
        Command::Policy(cmd) => policy::run(cmd),
        #[cfg(feature = "policy")]
        Command::Train(args) => policy::run_train(args),
    }
}
