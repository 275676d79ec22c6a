//! `astra sim`: run a scene in the physics simulation, optionally executing a trajectory file.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use astra_mpc::control::trajectory::JointState;
use astra_mpc::physics::{Camera, Frame, Sim, SimOptions, save_gif};
use astra_mpc::scenarios::executor::{Executor, ExecutorOptions, MotionEnd};
use clap::Args;
use nalgebra::UnitQuaternion;
use serde_json::{Value, json};

use super::emit;
use super::plan::load_scene;
use super::robot::{RobotArg, parse_q};
use super::table::render;
use astra_mpc::control::sampled::{Sample, SampledTrajectory};

#[derive(Debug, Args)]
pub struct SimArgs {
    #[command(flatten)]
    robot: RobotArg,
    /// The scene file (see README "Scene files"); its `[robot] start` is the start
    /// configuration (default `ready`).
    #[arg(long)]
    scene: PathBuf,
    /// A trajectory file to execute (the format `astra plan --out` writes); it must start at
    /// the start configuration.
    #[arg(long)]
    trajectory: Option<PathBuf>,
    /// Simulated time (s): at least the trajectory's duration; default 1 s past it (or 2 s
    /// without a trajectory).
    #[arg(long)]
    duration: Option<f64>,
    /// Physics step (s).
    #[arg(long, default_value_t = 0.001)]
    dt: f64,
    /// Write an animated GIF of the run (320×240, 10 frames per simulated second, from the
    /// default tabletop camera).
    #[arg(long)]
    render: Option<PathBuf>,
    /// Write the last frame from the same camera as PNG images: RGB to this path and depth
    /// (16-bit, millimetres) next to it as NAME.depth.png.
    #[arg(long)]
    snapshot: Option<PathBuf>,
    /// Print JSON instead of a summary.
    #[arg(long)]
    json: bool,
}

/// The least file time between two of the executor's targets (s).
const TARGET_SPACING_S: f64 = 0.01;

pub fn run(args: SimArgs) -> anyhow::Result<()> {
    let model = args.robot.load()?;
    let scene = load_scene(&args.scene)?;
    let start_name = scene.robot_start.clone().unwrap_or_else(|| "ready".into());
    let start = parse_q(&model, &start_name).context("the scene's [robot] start")?;
    let samples: Vec<Sample> = match &args.trajectory {
        None => Vec::new(),
        Some(path) => {
            let file = SampledTrajectory::read(path)?;
            file.validate(&model)
                .with_context(|| path.display().to_string())?;
            let first = file
                .samples
                .first()
                .with_context(|| format!("{}: no samples", path.display()))?;
            let off = first
                .q
                .iter()
                .zip(&start)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            if first.q.len() != start.len() || off > 1e-3 {
                bail!(
                    "{}: the trajectory starts {off:.4} rad away from the scene's start `{start_name}`",
                    path.display()
                );
            }
            file.samples
        }
    };
    let traj_duration = samples.last().map_or(0.0, |s| s.t);
    let duration = args.duration.unwrap_or(if samples.is_empty() {
        2.0
    } else {
        traj_duration + 1.0
    });
    if !(duration.is_finite() && duration >= 0.0) {
        bail!("--duration must be a non-negative number of seconds");
    }
    if duration + 1e-9 < traj_duration {
        bail!("--duration {duration} s is shorter than the trajectory ({traj_duration:.3} s)");
    }
    let options = SimOptions {
        dt: args.dt,
        ..SimOptions::default()
    };
    let mut sim = Sim::new(&model, &scene, &start, &options)?;
    let camera = Camera::tabletop(320, 240);
    let every = ((0.1 / args.dt).round() as u64).max(1);
    let mut frames: Vec<Frame> = Vec::new();
    let rendering = args.render.is_some();
    let mut observe = |s: &mut Sim| {
        if rendering && s.steps().is_multiple_of(every) {
            frames.push(s.render(&camera));
        }
    };
    let wall = Instant::now();
    let report = if samples.is_empty() {
        let steps = (duration / args.dt).round() as usize;
        for _ in 0..steps {
            sim.step()?;
            observe(&mut sim);
        }
        None
    } else {
        // Through the executor (the Controller in the loop, checking every command against
        // the scene): the samples are its targets, each passed at its velocity and
        // acceleration, then the last is held for the rest of the duration.
        // One target every TARGET_SPACING_S of the file's time at most (the controller
        // reaches at most one target per tick, so a file sampled at the tick or finer would
        // run slow), and the last sample.
        let mut targets: Vec<JointState> = Vec::new();
        let mut last_t = samples[0].t;
        for (k, s) in samples.iter().enumerate().skip(1) {
            if s.t - last_t >= TARGET_SPACING_S || k + 1 == samples.len() {
                targets.push(JointState {
                    q: s.q.clone(),
                    qd: s.qd.clone(),
                    qdd: s.qdd.clone(),
                });
                last_t = s.t;
            }
        }
        let checker = astra_mpc::control::CollisionChecker::new(&model, &scene);
        let mut exec = Executor::new(
            &model,
            checker,
            ExecutorOptions {
                dt: args.dt,
                settle_s: duration - traj_duration,
                ..ExecutorOptions::default()
            },
        )?;
        exec.follow_targets(&targets, traj_duration)
            .context("the trajectory file")?;
        // The motion within the duration (a blocked one ends by its patience past it).
        let limit = duration + ExecutorOptions::default().patience_s;
        let r = exec.run(&mut sim, limit, &mut |s| {
            observe(s);
            false
        })?;
        Some(r)
    };
    let wall_s = wall.elapsed().as_secs_f64();
    if let Some(path) = &args.render {
        if frames.is_empty() {
            frames.push(sim.render(&camera));
        }
        save_gif(&frames, 10, path)?;
    }
    if let Some(path) = &args.snapshot {
        let frame = sim.render(&camera);
        frame.save_png(path)?;
        frame.save_depth_png(&path.with_extension("depth.png"))?;
    }
    let q = sim.joint_positions();
    let width = sim.gripper_status().map(|g| g.width);
    let mut objects = serde_json::Map::new();
    let mut rows = Vec::new();
    for name in sim.object_names() {
        if let Some((x, _)) = sim.object_state(name) {
            let t = x.translation.vector;
            let r = UnitQuaternion::from_rotation_matrix(&x.rotation);
            objects.insert(
                name.to_string(),
                json!({"position": [t.x, t.y, t.z], "quaternion_xyzw": [r.i, r.j, r.k, r.w]}),
            );
            rows.push(vec![
                name.to_string(),
                format!("{:.4}", t.x),
                format!("{:.4}", t.y),
                format!("{:.4}", t.z),
            ]);
        }
    }
    let stopped = report.as_ref().and_then(|r| match &r.end {
        MotionEnd::Stopped(reason) => Some(reason.to_string()),
        MotionEnd::Blocked => Some("blocked: the arm could not reach the trajectory's end".into()),
        MotionEnd::TimedOut => Some("the trajectory did not end within --duration".into()),
        MotionEnd::Reached | MotionEnd::Interrupted => None,
    });
    let max_err = report.map(|r| r.max_tracking_error);
    if args.json {
        let out = json!({
            "sim_time_s": sim.time(),
            "steps": sim.steps(),
            "wall_time_s": wall_s,
            "max_tracking_error_rad": max_err.map_or(Value::Null, Value::from),
            "stopped": stopped.map_or(Value::Null, Value::from),
            "final": {"q": q, "gripper_width": width, "objects": objects},
        });
        return Ok(emit(&format!("{}\n", serde_json::to_string_pretty(&out)?))?);
    }
    let mut text = format!(
        "simulated {:.3} s in {} steps of {} s, {:.3} s wall ({:.1}× real time)\n",
        sim.time(),
        sim.steps(),
        args.dt,
        wall_s,
        sim.time() / wall_s.max(1e-9)
    );
    if let Some(e) = max_err {
        text.push_str(&format!("max joint tracking error {:.3} mrad\n", e * 1e3));
    }
    if let Some(why) = &stopped {
        text.push_str(&format!("the controller stopped the arm: {why}\n"));
    }
    text.push_str(&format!(
        "final q = [{}]{}\n",
        q.iter()
            .map(|v| format!("{v:.4}"))
            .collect::<Vec<_>>()
            .join(", "),
        width.map_or(String::new(), |w| format!(", gripper width {w:.4} m"))
    ));
    if !rows.is_empty() {
        text.push_str(&render(&["object", "x", "y", "z"], &rows));
    }
    Ok(emit(&text)?)
}
