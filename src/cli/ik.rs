//! `astra robot ik`: pose inverse kinematics from the command line, one pose or a batch.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use astra_mpc::control::{CollisionChecker, IkOptions, PoseIk, Scene, pose};
use astra_mpc::robots::RobotModel;
use clap::Args;
use nalgebra::IsometryMatrix3;
use serde_json::{Value, json};

use super::emit;
use super::robot::{RobotArg, parse_q};
use super::table::render;

#[derive(Debug, Args)]
pub struct IkArgs {
    #[command(flatten)]
    robot: RobotArg,
    /// The target pose `x,y,z,qx,qy,qz,qw` (metres; unit quaternion, normalised if not).
    #[arg(
        long,
        allow_hyphen_values = true,
        conflicts_with = "pose_file",
        required_unless_present = "pose_file"
    )]
    pose: Option<String>,
    /// A file with one JSON pose per line (`-` reads standard input; each line is answered
    /// as it arrives, and one longer than 64 KiB is an error).
    #[arg(long)]
    pose_file: Option<PathBuf>,
    /// The seed configuration (see `astra robot fk --help`). Default: `ready` when the robot
    /// has it, else the neutral configuration.
    #[arg(long, allow_hyphen_values = true)]
    seed_q: Option<String>,
    /// The frame to place. Default: the robot's TCP (`panda_hand_tcp` for the Panda).
    #[arg(long)]
    frame: Option<String>,
    /// A scene file: only collision-free solutions are accepted.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Print JSON (one object) instead of a table for a single --pose.
    #[arg(long)]
    json: bool,
}

struct Solver {
    model: RobotModel,
    ik: PoseIk,
    seed: Vec<f64>,
    options: IkOptions,
    checker: Option<CollisionChecker>,
}

impl Solver {
    /// One result object of the output format.
    fn solve(&mut self, target: &IsometryMatrix3<f64>) -> Value {
        let start = Instant::now();
        let mut data = self.checker.as_ref().map(|c| c.data());
        let collision = match (&self.checker, data.as_mut()) {
            (Some(c), Some(d)) => Some((c, d)),
            _ => None,
        };
        let r = self.ik.solve(target, &self.seed, &self.options, collision);
        let time_s = start.elapsed().as_secs_f64();
        match r {
            Ok(s) => json!({"ok": true, "q": s.q, "position_error": s.position_error,
                "rotation_error": s.rotation_error, "iterations": s.iterations,
                "attempts": s.attempts, "time_s": time_s, "reason": Value::Null}),
            Err(e) => json!({"ok": false, "q": Value::Null, "position_error": Value::Null,
                "rotation_error": Value::Null, "iterations": Value::Null, "attempts": Value::Null,
                "time_s": time_s, "reason": e.to_string()}),
        }
    }
}

pub fn run(args: IkArgs) -> anyhow::Result<()> {
    let model = args.robot.load()?;
    let frame = match &args.frame {
        Some(f) => f.clone(),
        None => match model.tcp() {
            Some(t) => model.link(t).name.clone(),
            None => bail!("the robot has no TCP: name the frame with --frame"),
        },
    };
    let ik = PoseIk::new(&model, &frame)?;
    let seed = match &args.seed_q {
        Some(q) => parse_q(&model, q)?,
        None => model
            .configuration("ready")
            .map(<[f64]>::to_vec)
            .unwrap_or_else(|| model.neutral_configuration()),
    };
    let checker = match &args.scene {
        Some(p) => Some(CollisionChecker::new(
            &model,
            &Scene::from_file(p).with_context(|| format!("loading scene {}", p.display()))?,
        )),
        None => None,
    };
    let mut solver = Solver {
        model,
        ik,
        seed,
        options: IkOptions::default(),
        checker,
    };
    match (&args.pose, &args.pose_file) {
        (Some(p), _) => {
            let target = pose::parse(p).context("--pose")?;
            let out = solver.solve(&target);
            if args.json {
                emit(&format!("{}\n", serde_json::to_string_pretty(&out)?))?;
            } else if out["ok"] == json!(true) {
                emit(&table(&solver.model, &frame, &out))?;
            }
            if out["ok"] != json!(true) {
                bail!(
                    "no IK solution for {frame}: {}",
                    out["reason"].as_str().unwrap_or("unknown")
                );
            }
            Ok(())
        }
        (None, Some(file)) => batch(&mut solver, file),
        (None, None) => bail!("give --pose or --pose-file"),
    }
}

fn table(model: &RobotModel, frame: &str, out: &Value) -> String {
    let q: Vec<f64> = out["q"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    let names = model.dof_names();
    let rows: Vec<Vec<String>> = q
        .iter()
        .enumerate()
        .map(|(i, v)| vec![names.get(i).unwrap_or(&"?").to_string(), format!("{v:.6}")])
        .collect();
    let f = |k: &str| out[k].as_f64().unwrap_or(f64::NAN);
    let mut text = format!(
        "{frame}: solved in {:.3} ms ({} iterations, {} attempts), position error {:.2e} m, rotation error {:.2e} rad\n",
        f("time_s") * 1e3,
        out["iterations"],
        out["attempts"],
        f("position_error"),
        f("rotation_error"),
    );
    text.push_str(&render(&["joint", "q"], &rows));
    text.push_str(&format!(
        "q = {}\n",
        q.iter()
            .map(|v| format!("{v:.6}"))
            .collect::<Vec<_>>()
            .join(",")
    ));
    text
}

fn batch(solver: &mut Solver, file: &std::path::Path) -> anyhow::Result<()> {
    let mut lines = super::InputLines::open(file)?;
    let name = lines.name().to_string();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    while let Some((i, text)) = lines.next_line()? {
        let target = pose::parse_json(text).with_context(|| format!("{name}:{i}"))?;
        serde_json::to_writer(&mut out, &solver.solve(&target))?;
        writeln!(out)?;
        out.flush()?;
    }
    Ok(())
}
