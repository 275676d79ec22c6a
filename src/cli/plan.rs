//! `astra plan` and `astra check-trajectory`: plan a motion in a scene, and check any sampled
//! trajectory file against the limits and the scene.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use astra_mpc::control::Scene;
use astra_mpc::control::planner::{PlanKind, PlanOptions, Planner};
use astra_mpc::control::sampled::SampledTrajectory;
use astra_mpc::control::trajectory::JointState;
use clap::Args;
use serde_json::json;

use super::emit;
use super::robot::{RobotArg, parse_q};
use super::table::render;

#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    robot: RobotArg,
    /// The scene file (see README "Scene files").
    #[arg(long)]
    scene: PathBuf,
    /// The start configuration (at rest): `ready` or comma-separated values.
    #[arg(long, allow_hyphen_values = true, default_value = "ready")]
    start: String,
    /// The goal pose of the TCP `x,y,z,qx,qy,qz,qw` (a collision-free IK solution is planned
    /// to).
    #[arg(
        long,
        allow_hyphen_values = true,
        conflicts_with = "goal_q",
        required_unless_present = "goal_q"
    )]
    goal_pose: Option<String>,
    /// The goal configuration.
    #[arg(long, allow_hyphen_values = true)]
    goal_q: Option<String>,
    /// Sample period of the output (s).
    #[arg(long, default_value_t = 0.001)]
    dt: f64,
    /// Scale on the velocity, acceleration and jerk limits, in (0, 1].
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Print the sampled trajectory as JSON.
    #[arg(long, conflicts_with = "out")]
    json: bool,
    /// Write the sampled trajectory as JSON to this file (written whole or not at all).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    #[command(flatten)]
    robot: RobotArg,
    /// A trajectory file in the format `astra plan` writes.
    file: PathBuf,
    /// The scene to check collisions against.
    #[arg(long)]
    scene: PathBuf,
    /// Collision-check resolution between samples (m): the most any point of the robot moves
    /// between two checked configurations.
    #[arg(long, default_value_t = 0.005)]
    resolution: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub(super) fn load_scene(path: &Path) -> anyhow::Result<Scene> {
    Scene::from_file(path).with_context(|| format!("loading scene {}", path.display()))
}

pub fn run_plan(args: PlanArgs) -> anyhow::Result<()> {
    if !(args.dt.is_finite() && args.dt > 0.0) {
        bail!("--dt must be a positive number of seconds, got {}", args.dt);
    }
    let model = args.robot.load()?;
    let scene = load_scene(&args.scene)?;
    let start = parse_q(&model, &args.start).context("--start")?;
    let options = PlanOptions {
        limit_scale: args.speed,
        ..PlanOptions::default()
    };
    let mut planner = Planner::new(&model, &scene, options)?;
    let start_state = JointState::at_rest(&start);
    let plan = match (&args.goal_pose, &args.goal_q) {
        (Some(p), _) => {
            let goal = astra_mpc::control::pose::parse(p).context("--goal-pose")?;
            planner.plan_to_pose(&start_state, &goal)
        }
        (None, Some(q)) => {
            let goal = parse_q(&model, q).context("--goal-q")?;
            planner.plan_to_config(&start_state, &goal)
        }
        (None, None) => bail!("give --goal-pose or --goal-q"),
    }
    .context("no plan")?;
    let traj = &plan.trajectory;
    let file =
        SampledTrajectory::from_trajectory(&model, traj, args.dt, plan.planning_time.as_secs_f64());
    if args.json {
        return Ok(emit(&format!("{}\n", file.to_json()))?);
    }
    let kind = match plan.kind {
        PlanKind::Direct => "direct".to_string(),
        PlanKind::Sampled { nodes } => format!("RRT-Connect ({nodes} nodes), shortcut"),
        PlanKind::Cartesian => "Cartesian".to_string(),
    };
    let mut text = format!(
        "plan: {kind}, {} waypoints, duration {:.3} s, planned in {:.2} ms, {} samples at {} s\n",
        plan.path.len(),
        traj.duration(),
        plan.planning_time.as_secs_f64() * 1e3,
        file.samples.len(),
        args.dt
    );
    if let Some(out) = &args.out {
        file.write(out)?;
        text.push_str(&format!("written to {}\n", out.display()));
    } else {
        let names = model.dof_names();
        let rows: Vec<Vec<String>> = plan
            .path
            .iter()
            .enumerate()
            .map(|(i, q)| {
                vec![
                    i.to_string(),
                    q.iter()
                        .zip(&names)
                        .map(|(v, _)| format!("{v:.4}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                ]
            })
            .collect();
        text.push_str(&render(&["waypoint", "q"], &rows));
        text.push_str("(--json or --out FILE for the sampled trajectory)\n");
    }
    Ok(emit(&text)?)
}

pub fn run_check(args: CheckArgs) -> anyhow::Result<()> {
    if !(args.resolution.is_finite() && args.resolution > 0.0) {
        bail!("--resolution must be a positive number of metres");
    }
    let model = args.robot.load()?;
    let scene = load_scene(&args.scene)?;
    let file = SampledTrajectory::read(&args.file)?;
    let problems = file
        .check(&model, &scene, args.resolution)
        .with_context(|| args.file.display().to_string())?;
    if args.json {
        let problems: Vec<serde_json::Value> = problems
            .iter()
            .map(|p| {
                json!({"t": p.t, "kind": p.kind.name(), "joint": p.joint, "value": p.value,
                    "limit": p.limit, "bodies": p.bodies})
            })
            .collect();
        let out = json!({"ok": problems.is_empty(), "samples": file.samples.len(),
            "duration": file.duration, "problems": problems});
        emit(&format!("{}\n", serde_json::to_string_pretty(&out)?))?;
    } else if problems.is_empty() {
        emit(&format!(
            "ok: {} samples over {:.3} s within every limit and collision-free at {} m\n",
            file.samples.len(),
            file.duration,
            args.resolution
        ))?;
    } else {
        let rows: Vec<Vec<String>> = problems
            .iter()
            .map(|p| {
                vec![
                    format!("{:.4}", p.t),
                    p.kind.name().to_string(),
                    p.joint.clone().unwrap_or_default(),
                    p.value.map_or(String::new(), |v| format!("{v:.5}")),
                    p.limit.map_or(String::new(), |v| format!("{v:.5}")),
                    p.bodies
                        .as_ref()
                        .map_or(String::new(), |b| format!("{} / {}", b[0], b[1])),
                ]
            })
            .collect();
        emit(&format!(
            "{} problems\n{}",
            problems.len(),
            render(
                &["t", "problem", "joint", "value", "limit", "bodies"],
                &rows
            )
        ))?;
    }
    if !problems.is_empty() {
        bail!("the trajectory has {} problems", problems.len());
    }
    Ok(())
}
