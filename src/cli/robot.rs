//! `astra robot ...`: inspect a robot description, forward kinematics and Jacobians.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};
use astra_mpc::robots::{
    Geometry, JacobianFrame, KinematicsData, LinkId, RobotModel, forward_kinematics, frame_jacobian,
};
use clap::{Args, Subcommand};
use nalgebra::{IsometryMatrix3, Matrix6xX, UnitQuaternion};
use serde_json::{Value, json};

use super::emit;
use super::table::{num, render};

#[derive(Debug, Subcommand)]
pub enum RobotCommand {
    /// Links, joints (type, axis, limits), the base-to-TCP chain, collision shapes and named
    /// configurations.
    Info {
        #[command(flatten)]
        robot: RobotArg,
        /// Print JSON instead of tables.
        #[arg(long)]
        json: bool,
    },
    /// Forward kinematics: the pose of frames at a configuration.
    ///
    /// Q is comma-separated values for the independent joints in the order `robot info` lists
    /// them (joints left out keep 0 clamped into their limits), or a named configuration such
    /// as `ready`. With --q-file every input line is a JSON array (or a Q string) and every
    /// output line a JSON object.
    Fk {
        #[command(flatten)]
        robot: RobotArg,
        /// The configuration: `ready`, or values such as `0,-0.785,0,-2.356,0,1.571,0.785`.
        #[arg(
            long,
            allow_hyphen_values = true,
            conflicts_with = "q_file",
            required_unless_present = "q_file"
        )]
        q: Option<String>,
        /// A file with one configuration per line (`-` reads standard input; each line is
        /// answered as it arrives, and one longer than 64 KiB is an error).
        #[arg(long)]
        q_file: Option<PathBuf>,
        /// Frames to report, comma-separated (default: all).
        #[arg(long, value_delimiter = ',')]
        frames: Option<Vec<String>>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// The geometric Jacobian of a frame (6 × n: rows vx vy vz wx wy wz at the frame origin,
    /// world-aligned axes unless --local).
    Jacobian {
        #[command(flatten)]
        robot: RobotArg,
        /// The configuration (see `astra robot fk --help`).
        #[arg(long, allow_hyphen_values = true)]
        q: String,
        /// The frame (a link name), e.g. panda_hand_tcp.
        #[arg(long)]
        frame: String,
        /// Express the rows in the frame's own axes instead of the world's.
        #[arg(long)]
        local: bool,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics: joint values that put a frame at a pose (to 1e-5 m and 1e-4 rad).
    ///
    /// With --pose-file every input line is `{"position":[x,y,z],"quaternion_xyzw":[x,y,z,w]}`
    /// and every output line `{"ok":..,"q":[..],"position_error":..,"rotation_error":..,
    /// "iterations":..,"time_s":..,"reason":..}`; unsolvable poses are reported and the batch
    /// goes on, a malformed line stops it with its line number. A single --pose that cannot be
    /// solved exits non-zero with the reason.
    Ik(super::ik::IkArgs),
}

#[derive(Debug, Args)]
pub struct RobotArg {
    /// A URDF file (its sidecar NAME.toml next to it is read when present). Default: the
    /// built-in Franka Panda with hand.
    #[arg(long, global = true)]
    urdf: Option<PathBuf>,
}

impl RobotArg {
    pub(super) fn load(&self) -> anyhow::Result<RobotModel> {
        let model = match &self.urdf {
            None => astra_mpc::robots::panda(),
            Some(p) => RobotModel::from_urdf_file(p)
                .with_context(|| format!("loading robot {}", p.display()))?,
        };
        for w in model.warnings() {
            eprintln!("warning: {w}");
        }
        Ok(model)
    }
}

pub fn run(cmd: RobotCommand) -> anyhow::Result<()> {
    match cmd {
        RobotCommand::Info { robot, json } => info(&robot.load()?, json),
        RobotCommand::Fk {
            robot,
            q,
            q_file,
            frames,
            json,
        } => {
            let model = robot.load()?;
            let frames = resolve_frames(&model, frames.as_deref())?;
            match (q, q_file) {
                (Some(q), _) => {
                    let q = parse_q(&model, &q)?;
                    fk_one(&model, &q, &frames, json)
                }
                (None, Some(file)) => fk_batch(&model, &file, &frames),
                (None, None) => bail!("give --q or --q-file"),
            }
        }
        RobotCommand::Jacobian {
            robot,
            q,
            frame,
            local,
            json,
        } => {
            let model = robot.load()?;
            let q = parse_q(&model, &q)?;
            jacobian(&model, &q, &frame, local, json)
        }
        RobotCommand::Ik(args) => super::ik::run(args),
    }
}

pub(super) fn parse_q(model: &RobotModel, q: &str) -> anyhow::Result<Vec<f64>> {
    let q = model.parse_configuration(q)?;
    for (i, v) in model.limit_violations(&q) {
        let l = model.dof_limits(i);
        eprintln!(
            "warning: joint `{}` = {v} is outside its limits [{}, {}]",
            model.dof_names()[i],
            l.lower,
            l.upper
        );
    }
    Ok(q)
}

fn resolve_frames(model: &RobotModel, names: Option<&[String]>) -> anyhow::Result<Vec<LinkId>> {
    match names {
        None => Ok((0..model.links().len()).map(LinkId).collect()),
        Some(names) => names.iter().map(|n| Ok(model.link_id(n.trim())?)).collect(),
    }
}

fn geometry_json(g: &Geometry) -> Value {
    match g {
        Geometry::Box { size } => json!({"shape": "box", "size": [size.x, size.y, size.z]}),
        Geometry::Cylinder { radius, length } => {
            json!({"shape": "cylinder", "radius": radius, "length": length})
        }
        Geometry::Capsule { radius, length } => {
            json!({"shape": "capsule", "radius": radius, "length": length})
        }
        Geometry::Sphere { radius } => json!({"shape": "sphere", "radius": radius}),
        Geometry::ConvexMesh { source, points } => {
            json!({"shape": "mesh", "file": source.display().to_string(), "hull_points": points.len()})
        }
        Geometry::RoundedMesh {
            source,
            points,
            radius,
        } => json!({
            "shape": "rounded_mesh",
            "file": source.display().to_string(),
            "hull_points": points.len(),
            "radius": radius,
        }),
        Geometry::ConvexHull { points } => json!({"shape": "hull", "hull_points": points.len()}),
        Geometry::Compound { parts } => json!({
            "shape": "compound",
            "parts": parts
                .iter()
                .map(|(x, g)| json!({"origin": origin_json(x), "geometry": geometry_json(g)}))
                .collect::<Vec<_>>(),
        }),
    }
}

fn geometry_text(g: &Geometry) -> String {
    match g {
        Geometry::Box { size } => format!("box {:.4} x {:.4} x {:.4}", size.x, size.y, size.z),
        Geometry::Cylinder { radius, length } => format!("cylinder r {radius:.4} l {length:.4}"),
        Geometry::Capsule { radius, length } => format!("capsule r {radius:.4} l {length:.4}"),
        Geometry::Sphere { radius } => format!("sphere r {radius:.4}"),
        Geometry::ConvexMesh { source, points } => {
            format!(
                "mesh hull of {} points ({})",
                points.len(),
                source.display()
            )
        }
        Geometry::RoundedMesh {
            source,
            points,
            radius,
        } => format!(
            "mesh hull of {} points grown by {radius:.4} ({})",
            points.len(),
            source.display()
        ),
        Geometry::ConvexHull { points } => format!("hull of {} points", points.len()),
        Geometry::Compound { parts } => format!("compound of {} parts", parts.len()),
    }
}

fn origin_json(x: &IsometryMatrix3<f64>) -> Value {
    let (r, p, y) = x.rotation.euler_angles();
    let t = x.translation.vector;
    json!({"xyz": [t.x, t.y, t.z], "rpy": [r, p, y]})
}

fn info(model: &RobotModel, as_json: bool) -> anyhow::Result<()> {
    let name_of = |l: LinkId| model.link(l).name.clone();
    let tcp_chain = model
        .tcp()
        .map(|t| model.chain(&name_of(model.base()), &name_of(t)))
        .transpose()?;
    if as_json {
        let joints: Vec<Value> = model
            .joints()
            .iter()
            .map(|j| {
                let limits = j.limits.map(|l| {
                    json!({"lower": l.lower, "upper": l.upper, "velocity": l.velocity,
                           "effort": l.effort, "acceleration": l.acceleration, "jerk": l.jerk})
                });
                json!({
                    "name": j.name, "type": j.kind.as_str(),
                    "parent": name_of(j.parent), "child": name_of(j.child),
                    "origin": origin_json(&j.origin),
                    "axis": [j.axis.x, j.axis.y, j.axis.z],
                    "limits": limits,
                    "configuration_index": j.dof,
                    "mimic": j.mimic.map(|m| json!({"joint": model.joint(m.joint).name,
                        "multiplier": m.multiplier, "offset": m.offset})),
                })
            })
            .collect();
        let links: Vec<Value> = model
            .links()
            .iter()
            .map(|l| {
                json!({"name": l.name,
                       "parent_joint": l.parent_joint.map(|j| model.joint(j).name.clone()),
                       "mass": l.inertial.map(|i| i.mass)})
            })
            .collect();
        let collision: Vec<Value> = model
            .collision_shapes()
            .iter()
            .map(|c| {
                let mut v = geometry_json(&c.geometry);
                v["link"] = json!(name_of(c.link));
                v["name"] = json!(c.name);
                v["origin"] = origin_json(&c.origin);
                v
            })
            .collect();
        let configurations: serde_json::Map<String, Value> = model
            .configurations()
            .iter()
            .map(|(n, q)| (n.clone(), json!(q)))
            .collect();
        let out = json!({
            "name": model.name(),
            "source": model.source(),
            "root": name_of(model.root()),
            "base": name_of(model.base()),
            "tcp": model.tcp().map(name_of),
            "configuration_joints": model.dof_names(),
            "links": links,
            "joints": joints,
            "chain": tcp_chain.as_ref().map(|c| json!({
                "base": name_of(c.base), "tip": name_of(c.tip),
                "joints": c.joints.iter().map(|j| model.joint(*j).name.clone()).collect::<Vec<_>>(),
                "configuration_indices": c.dofs,
            })),
            "collision_shapes": collision,
            "safety_margin": model.safety_margin(),
            "allowed_collision_pairs": model.allowed_collision_pairs().iter()
                .map(|(a, b)| json!([name_of(*a), name_of(*b)])).collect::<Vec<_>>(),
            "configurations": configurations,
        });
        emit(&format!("{}\n", serde_json::to_string_pretty(&out)?))?;
        return Ok(());
    }

    let mut out = String::new();
    out.push_str(&format!(
        "robot `{}` from {}\n{} links, {} joints, {} independent joints (configuration order below)\n",
        model.name(),
        model.source(),
        model.links().len(),
        model.joints().len(),
        model.nq()
    ));
    out.push_str(&format!(
        "root {}, base {}, tcp {}, safety margin {} m\n\n",
        name_of(model.root()),
        name_of(model.base()),
        model.tcp().map_or("(none)".into(), name_of),
        model.safety_margin()
    ));
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| num(v, 1));
    let rows: Vec<Vec<String>> = model
        .joints()
        .iter()
        .map(|j| {
            let l = j.limits;
            vec![
                j.dof.map_or("-".into(), |d| d.to_string()),
                j.name.clone(),
                j.kind.as_str().into(),
                format!("{} -> {}", name_of(j.parent), name_of(j.child)),
                if j.kind.is_movable() {
                    format!("{:.3} {:.3} {:.3}", j.axis.x, j.axis.y, j.axis.z)
                } else {
                    "-".into()
                },
                l.map_or("-".into(), |l| num(l.lower, 4)),
                l.map_or("-".into(), |l| num(l.upper, 4)),
                l.map_or("-".into(), |l| num(l.velocity, 3)),
                l.map_or("-".into(), |l| opt(l.acceleration)),
                l.map_or("-".into(), |l| opt(l.jerk)),
                l.map_or("-".into(), |l| num(l.effort, 1)),
                j.mimic.map_or(String::new(), |m| {
                    format!(
                        "mimics {} (x{} {:+})",
                        model.joint(m.joint).name,
                        m.multiplier,
                        m.offset
                    )
                }),
            ]
        })
        .collect();
    out.push_str("joints\n");
    out.push_str(&render(
        &[
            "q",
            "joint",
            "type",
            "parent -> child",
            "axis",
            "lower",
            "upper",
            "vel",
            "acc",
            "jerk",
            "effort",
            "",
        ],
        &rows,
    ));
    if let Some(c) = &tcp_chain {
        out.push_str(&format!(
            "\nchain {} -> {}: {}\n",
            name_of(c.base),
            name_of(c.tip),
            c.joints
                .iter()
                .map(|j| model.joint(*j).name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let rows: Vec<Vec<String>> = model
        .collision_shapes()
        .iter()
        .map(|c| {
            let t = c.origin.translation.vector;
            vec![
                name_of(c.link),
                geometry_text(&c.geometry),
                format!("{:.4} {:.4} {:.4}", t.x, t.y, t.z),
            ]
        })
        .collect();
    out.push_str("\ncollision shapes\n");
    out.push_str(&render(&["link", "shape", "origin xyz"], &rows));
    if !model.allowed_collision_pairs().is_empty() {
        out.push_str("\nallowed collision pairs: ");
        out.push_str(
            &model
                .allowed_collision_pairs()
                .iter()
                .map(|(a, b)| format!("{}/{}", name_of(*a), name_of(*b)))
                .collect::<Vec<_>>()
                .join(", "),
        );
        out.push('\n');
    }
    out.push_str("\nnamed configurations\n");
    if model.configurations().is_empty() {
        out.push_str("(none)\n");
    } else {
        let rows: Vec<Vec<String>> = model
            .configurations()
            .iter()
            .map(|(n, q)| {
                vec![
                    n.clone(),
                    q.iter()
                        .map(|v| format!("{v:.4}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                ]
            })
            .collect();
        out.push_str(&render(&["name", "q"], &rows));
    }
    emit(&out)?;
    Ok(())
}

fn pose_json(x: &IsometryMatrix3<f64>) -> Value {
    let t = x.translation.vector;
    let q = UnitQuaternion::from_rotation_matrix(&x.rotation);
    let m = x.to_homogeneous();
    let matrix: Vec<Vec<f64>> = (0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect())
        .collect();
    json!({"position": [t.x, t.y, t.z], "quaternion_xyzw": [q.i, q.j, q.k, q.w], "matrix": matrix})
}

fn fk_json(model: &RobotModel, data: &KinematicsData, q: &[f64], frames: &[LinkId]) -> Value {
    let map: serde_json::Map<String, Value> = frames
        .iter()
        .map(|f| (model.link(*f).name.clone(), pose_json(data.pose(*f))))
        .collect();
    json!({"q": q, "frames": map})
}

fn fk_one(model: &RobotModel, q: &[f64], frames: &[LinkId], as_json: bool) -> anyhow::Result<()> {
    let mut data = KinematicsData::new(model);
    forward_kinematics(model, &mut data, q)?;
    if as_json {
        emit(&format!(
            "{}\n",
            serde_json::to_string_pretty(&fk_json(model, &data, q, frames))?
        ))?;
        return Ok(());
    }
    let mut text = format!(
        "q = [{}]\n",
        q.iter().map(|v| num(*v, 6)).collect::<Vec<_>>().join(", ")
    );
    let rows: Vec<Vec<String>> = frames
        .iter()
        .map(|f| {
            let x = data.pose(*f);
            let t = x.translation.vector;
            let r = UnitQuaternion::from_rotation_matrix(&x.rotation);
            let (roll, pitch, yaw) = x.rotation.euler_angles();
            vec![
                model.link(*f).name.clone(),
                num(t.x, 6),
                num(t.y, 6),
                num(t.z, 6),
                num(r.i, 6),
                num(r.j, 6),
                num(r.k, 6),
                num(r.w, 6),
                format!("{} {} {}", num(roll, 4), num(pitch, 4), num(yaw, 4)),
            ]
        })
        .collect();
    text.push_str(&render(
        &["frame", "x", "y", "z", "qx", "qy", "qz", "qw", "rpy"],
        &rows,
    ));
    Ok(emit(&text)?)
}

/// One configuration per line, one JSON object per output line, written and flushed as each
/// line is read (a bad line stops with its line number after the earlier results are out).
fn fk_batch(model: &RobotModel, file: &std::path::Path, frames: &[LinkId]) -> anyhow::Result<()> {
    let mut lines = super::InputLines::open(file)?;
    let name = lines.name().to_string();
    let mut data = KinematicsData::new(model);
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    while let Some((i, text)) = lines.next_line()? {
        // A JSON array of numbers is a Q string too (`RobotModel::parse_configuration`).
        let q = model
            .parse_configuration(text)
            .with_context(|| format!("{name}:{i}"))?;
        forward_kinematics(model, &mut data, &q).with_context(|| format!("{name}:{i}"))?;
        serde_json::to_writer(&mut out, &fk_json(model, &data, &q, frames))?;
        writeln!(out)?;
        out.flush()?;
    }
    Ok(())
}

fn jacobian(
    model: &RobotModel,
    q: &[f64],
    frame: &str,
    local: bool,
    as_json: bool,
) -> anyhow::Result<()> {
    let id = model.link_id(frame)?;
    let mut data = KinematicsData::new(model);
    let mut j = Matrix6xX::zeros(model.nq());
    let reference = if local {
        JacobianFrame::Local
    } else {
        JacobianFrame::WorldAligned
    };
    frame_jacobian(model, &mut data, q, id, reference, &mut j)?;
    let rows: Vec<Vec<f64>> = (0..6)
        .map(|r| (0..model.nq()).map(|c| j[(r, c)]).collect())
        .collect();
    if as_json {
        let out = json!({"frame": frame, "q": q,
            "axes": if local { "local" } else { "world" }, "jacobian": rows});
        emit(&format!("{}\n", serde_json::to_string_pretty(&out)?))?;
        return Ok(());
    }
    let mut text = format!(
        "jacobian of {frame} ({} axes) at q = [{}]\n",
        if local { "local" } else { "world-aligned" },
        q.iter()
            .map(|v| format!("{v:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let names = model.dof_names();
    let mut headers = vec![""];
    headers.extend(names.iter().copied());
    let labels = ["vx", "vy", "vz", "wx", "wy", "wz"];
    let table: Vec<Vec<String>> = rows
        .iter()
        .enumerate()
        .map(|(r, row)| {
            let mut cells = vec![labels[r].to_string()];
            cells.extend(row.iter().map(|v| num(*v, 5)));
            cells
        })
        .collect();
    text.push_str(&render(&headers, &table));
    Ok(emit(&text)?)
}
