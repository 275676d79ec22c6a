//! Command-line parsing and dispatch. Domain logic lives in the workspace crates; this module
//! only reads arguments, calls them and formats the results.

mod ik;
mod robot;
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
}

/// Writes `text` to standard output. A closed pipe (`astra ... | head`) is reported as
/// [`std::io::ErrorKind::BrokenPipe`], which `main` treats as a normal end.
pub fn emit(text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()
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
    }
}
