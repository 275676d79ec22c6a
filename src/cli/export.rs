//! `astra export`: datasets in other projects' formats.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use serde_json::json;

use super::emit;

#[derive(Debug, Subcommand)]
pub enum ExportCommand {
    /// Write an `astra generate` dataset as a LeRobot v3.0 dataset, state-only: meta/info.json,
    /// meta/stats.json, meta/tasks.parquet (the prompts), meta/episodes/…/file-000.parquet and
    /// data/chunk-000/file-000.parquet with one row per decision: `observation.state`
    /// (proprioception, then the object tokens padded to the most any frame has),
    /// `observation.object_mask`, `action` (the label of labelled data, else the executed
    /// keypose: x, y, z, roll, pitch, yaw, gripper), `action.bins`, `action.executed`,
    /// `next.reward`, `next.done`, and LeRobot's timestamp and indices. Load it in Python with
    /// `LeRobotDataset("astra/NAME", root=OUT)`. OUT must not exist; it appears whole or not
    /// at all.
    Lerobot(LerobotArgs),
}

#[derive(Debug, Args)]
pub struct LerobotArgs {
    /// The dataset folder (`astra generate --out`).
    dataset: PathBuf,
    /// The LeRobot dataset folder to create.
    out: PathBuf,
    /// Frames (decisions) per second of the timeline: timestamp = frame_index / fps.
    #[arg(long, default_value_t = 1)]
    fps: u32,
    /// `robot_type` in meta/info.json.
    #[arg(long, default_value = "franka_panda")]
    robot_type: String,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(cmd: ExportCommand) -> anyhow::Result<()> {
    match cmd {
        ExportCommand::Lerobot(args) => lerobot(args),
    }
}

fn lerobot(args: LerobotArgs) -> anyhow::Result<()> {
    let options = astra_mpc::lerobot::ExportOptions {
        fps: args.fps,
        robot_type: args.robot_type.clone(),
    };
    let s = astra_mpc::lerobot::export(&args.dataset, &args.out, &options)
        .with_context(|| format!("exporting {}", args.dataset.display()))?;
    if args.json {
        let v = json!({
            "out": args.out.display().to_string(),
            "codebase_version": astra_mpc::lerobot::CODEBASE_VERSION,
            "episodes": s.episodes, "empty_episodes": s.empty_episodes,
            "skipped_steps": s.skipped_steps, "frames": s.frames,
            "tasks": s.tasks, "object_slots": s.object_slots, "state_dim": s.state_dim,
            "action": if s.labelled { "label" } else { "executed" },
        });
        emit(&format!("{}\n", serde_json::to_string_pretty(&v)?))?;
    } else {
        emit(&format!(
            "{}: LeRobot {} dataset, {} episodes ({} without a decision left out), {} frames \
             ({} steps without bins left out), {} tasks; observation.state {} numbers ({} object \
             slots); action = the {}\n",
            args.out.display(),
            astra_mpc::lerobot::CODEBASE_VERSION,
            s.episodes,
            s.empty_episodes,
            s.frames,
            s.skipped_steps,
            s.tasks,
            s.state_dim,
            s.object_slots,
            if s.labelled {
                "expert's labels"
            } else {
                "executed keyposes"
            },
        ))?;
    }
    Ok(())
}
