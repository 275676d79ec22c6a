//! `astra plan` and `astra check-trajectory`: plan a motion in a scene, and check any sampled
//! trajectory file against the limits and the scene.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use astra_mpc::control::planner::{PlanKind, PlanOptions, Planner};
use astra_mpc::control::trajectory::JointState;
use astra_mpc::control::{CollisionChecker, Scene};
use astra_mpc::robots::RobotModel;
use clap::Args;
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::emit;
use super::ik::parse_pose;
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

/// One sample of the trajectory file format.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Sample {
    pub(super) t: f64,
    pub(super) q: Vec<f64>,
    pub(super) qd: Vec<f64>,
    pub(super) qdd: Vec<f64>,
}

/// The trajectory file format.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TrajectoryFile {
    pub(super) joint_names: Vec<String>,
    pub(super) duration: f64,
    pub(super) dt: f64,
    pub(super) plan_time_s: f64,
    pub(super) samples: Vec<Sample>,
}

pub(super) fn load_scene(path: &Path) -> anyhow::Result<Scene> {
    Scene::from_file(path).with_context(|| format!("loading scene {}", path.display()))
}

/// Writes `text` to `path` whole or not at all ([`astra_fs::write_atomic`]).
fn write_atomically(path: &Path, text: &str) -> anyhow::Result<()> {
    astra_fs::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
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
            let goal = parse_pose(p).context("--goal-pose")?;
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
    let samples: Vec<Sample> = traj
        .samples(args.dt)
        .into_iter()
        .map(|p| Sample {
            t: p.t,
            q: p.q,
            qd: p.qd,
            qdd: p.qdd,
        })
        .collect();
    let file = TrajectoryFile {
        joint_names: model.dof_names().iter().map(|s| s.to_string()).collect(),
        duration: traj.duration(),
        dt: args.dt,
        plan_time_s: plan.planning_time.as_secs_f64(),
        samples,
    };
    if args.json {
        let text = serde_json::to_string(&file)?;
        return Ok(emit(&format!("{text}\n"))?);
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
        write_atomically(out, &serde_json::to_string(&file)?)?;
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

/// One problem found by `check-trajectory`.
#[derive(Debug, Serialize)]
struct Problem {
    t: f64,
    kind: String,
    joint: Option<String>,
    value: Option<f64>,
    limit: Option<f64>,
    bodies: Option<[String; 2]>,
}

pub fn run_check(args: CheckArgs) -> anyhow::Result<()> {
    if !(args.resolution.is_finite() && args.resolution > 0.0) {
        bail!("--resolution must be a positive number of metres");
    }
    let model = args.robot.load()?;
    let scene = load_scene(&args.scene)?;
    let text = std::fs::read_to_string(&args.file)
        .with_context(|| format!("reading {}", args.file.display()))?;
    let file: TrajectoryFile = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a trajectory file", args.file.display()))?;
    let problems = check(&model, &scene, &file, args.resolution)
        .with_context(|| args.file.display().to_string())?;
    if args.json {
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
                    p.kind.clone(),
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

/// The file's samples fit `model` (joint names, lengths), are finite, and their times increase.
pub(super) fn validate_samples(model: &RobotModel, file: &TrajectoryFile) -> anyhow::Result<()> {
    let names = model.dof_names();
    if file.joint_names.len() != names.len()
        || file.joint_names.iter().zip(&names).any(|(a, b)| a != b)
    {
        bail!(
            "joint names {:?} do not match the robot's {:?}",
            file.joint_names,
            names
        );
    }
    let nq = model.nq();
    for (k, s) in file.samples.iter().enumerate() {
        if s.q.len() != nq || s.qd.len() != nq || s.qdd.len() != nq {
            bail!("sample {k}: q, qd and qdd need {nq} values each");
        }
        if !s.t.is_finite()
            || s.q
                .iter()
                .chain(&s.qd)
                .chain(&s.qdd)
                .any(|v| !v.is_finite())
        {
            bail!("sample {k}: a value is not finite");
        }
        if k > 0 && s.t <= file.samples[k - 1].t {
            bail!("sample {k}: times must increase");
        }
    }
    Ok(())
}

fn check(
    model: &RobotModel,
    scene: &Scene,
    file: &TrajectoryFile,
    resolution: f64,
) -> anyhow::Result<Vec<Problem>> {
    validate_samples(model, file)?;
    let names = model.dof_names();
    let nq = model.nq();
    let checker = CollisionChecker::new(model, scene);
    let mut data = checker.data();
    let mut problems = Vec::new();
    let tol = 1e-6;
    let mut push = |t: f64, kind: &str, joint: usize, value: f64, limit: f64| {
        problems.push(Problem {
            t,
            kind: kind.to_string(),
            joint: Some(names[joint].to_string()),
            value: Some(value),
            limit: Some(limit),
            bodies: None,
        });
    };
    for (k, s) in file.samples.iter().enumerate() {
        for d in 0..nq {
            let l = model.dof_limits(d);
            if s.q[d] < l.lower - tol {
                push(s.t, "position", d, s.q[d], l.lower);
            } else if s.q[d] > l.upper + tol {
                push(s.t, "position", d, s.q[d], l.upper);
            }
            if s.qd[d].abs() > l.velocity * (1.0 + tol) {
                push(s.t, "velocity", d, s.qd[d], l.velocity);
            }
            if let Some(a) = l.acceleration
                && s.qdd[d].abs() > a * (1.0 + tol)
            {
                push(s.t, "acceleration", d, s.qdd[d], a);
            }
            if k > 0
                && let Some(j) = l.jerk
            {
                let prev = &file.samples[k - 1];
                let jerk = (s.qdd[d] - prev.qdd[d]) / (s.t - prev.t);
                if jerk.abs() > j * (1.0 + 1e-3) {
                    push(s.t, "jerk", d, jerk, j);
                }
            }
        }
    }
    for (k, s) in file.samples.iter().enumerate() {
        let hit = if k == 0 {
            checker.first_collision(&mut data, &s.q)?.map(|p| (s.t, p))
        } else {
            let prev = &file.samples[k - 1];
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
                kind: "collision".into(),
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
    if let Some(last) = file.samples.last()
        && last.qd.iter().chain(&last.qdd).any(|v| v.abs() > 1e-6)
    {
        problems.push(Problem {
            t: last.t,
            kind: "not at rest at the end".into(),
            joint: None,
            value: None,
            limit: None,
            bodies: None,
        });
    }
    problems.sort_by(|a, b| a.t.total_cmp(&b.t));
    Ok(problems)
}
