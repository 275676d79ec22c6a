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

/// A line reader over `file` (`-`: standard input) and the name to report it by.
pub fn open_lines(file: &std::path::Path) -> anyhow::Result<(Box<dyn std::io::BufRead>, String)> {
    use anyhow::Context;
    if file.as_os_str() == "-" {
        return Ok((Box::new(std::io::stdin().lock()), "<stdin>".to_string()));
    }
    let f = std::fs::File::open(file).with_context(|| format!("opening {}", file.display()))?;
    Ok((
        Box::new(std::io::BufReader::new(f)),
        file.display().to_string(),
    ))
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
