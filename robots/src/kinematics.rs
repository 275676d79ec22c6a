//! Forward kinematics and geometric Jacobians over a preallocated workspace.
//!
//! # The maths
//!
//! Every joint is factored once, at load time, as `X_PC(q) = pre · M_z(q) · post`, where
//! `pre = X_PJ · R_a` (the URDF origin followed by a rotation `R_a` taking local z onto the joint
//! axis `a`), `M_z(q)` is a rotation about (revolute) or translation along (prismatic) z, and
//! `post = R_a⁻¹`. For the usual z axis `R_a = I` and `post` vanishes. Along the path from the
//! root to one frame, each `post`, the fixed joints and the next `pre` are fused into one
//! transform, so evaluating the pose of a frame costs one rigid-transform product and one
//! sin/cos per movable joint on its path plus one final product.
//!
//! The geometric Jacobian of frame `F` (rows `v_x v_y v_z ω_x ω_y ω_z`, world-aligned axes, at
//! the frame origin `p_F`) has for each revolute joint `j` with world axis `a_j` through `p_j`
//! the column `[a_j × (p_F − p_j); a_j]`, and for a prismatic one `[a_j; 0]`. A mimic joint
//! `q_m = k·q_s + c` adds `k` times its column to the column of `q_s`. In the frame's own axes
//! both halves are rotated by `R_WF⁻¹`.

use nalgebra::{IsometryMatrix3, Matrix3, Matrix6xX, Rotation3, Vector3};

use crate::error::KinematicsError;
use crate::model::{ChainStep, FramePath, JointFactor, JointKind, LinkId, RobotModel};

/// In which axes a Jacobian's rows are expressed. The linear rows are always the velocity of
/// the frame's origin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum JacobianFrame {
    /// Axes of the world (the root link): `[v_WF; ω_WF]` expressed in W.
    #[default]
    WorldAligned,
    /// The frame's own axes: `[R_WFᵀ v_WF; R_WFᵀ ω_WF]`.
    Local,
}

/// Mutable workspace of kinematics queries for one model: the pose of every link and scratch
/// space for Jacobians. Create it once with [`KinematicsData::new`]; queries allocate nothing.
#[derive(Debug, Clone)]
pub struct KinematicsData {
    poses: Vec<IsometryMatrix3<f64>>,
    axes: Vec<Vector3<f64>>,
    origins: Vec<Vector3<f64>>,
}

impl KinematicsData {
    /// A workspace sized for `model`.
    pub fn new(model: &RobotModel) -> Self {
        Self {
            poses: vec![IsometryMatrix3::identity(); model.links.len()],
            axes: vec![Vector3::zeros(); model.max_steps],
            origins: vec![Vector3::zeros(); model.max_steps],
        }
    }

    /// `X_WL`: the pose of `link` in the root frame from the last [`forward_kinematics`] call
    /// (or, for the frames on its path, the last [`frame_pose`]/[`frame_jacobian`] call).
    pub fn pose(&self, link: LinkId) -> &IsometryMatrix3<f64> {
        &self.poses[link.0]
    }

    /// All link poses, indexed by [`LinkId`].
    pub fn poses(&self) -> &[IsometryMatrix3<f64>] {
        &self.poses
    }
}

/// Rotation taking local z onto `axis`.
fn z_to_axis(axis: &Vector3<f64>) -> Rotation3<f64> {
    let z = Vector3::z();
    Rotation3::rotation_between(&z, axis)
        .unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI))
}

/// Precomputes the joint factors and the per-frame paths (called once at load time).
pub(crate) fn compile(model: &mut RobotModel) {
    let mut factors = Vec::with_capacity(model.joints.len());
    for j in &model.joints {
        if j.kind.is_movable() {
            let ra = z_to_axis(&j.axis);
            let is_z = (ra.matrix() - Matrix3::identity()).abs().max() < 1e-15;
            factors.push(JointFactor {
                pre: if is_z {
                    j.origin
                } else {
                    j.origin * IsometryMatrix3::from_parts(Default::default(), ra)
                },
                post: (!is_z).then(|| ra.inverse()),
            });
        } else {
            factors.push(JointFactor {
                pre: j.origin,
                post: None,
            });
        }
    }
    let mut paths = Vec::with_capacity(model.links.len());
    let mut max_steps = 0;
    for l in 0..model.links.len() {
        let mut chain = Vec::new();
        let mut cur = LinkId(l);
        while let Some(j) = model.links[cur.0].parent_joint {
            chain.push(j);
            cur = model.joints[j.0].parent;
        }
        chain.reverse();
        let mut acc = IsometryMatrix3::identity();
        let mut steps = Vec::new();
        for j in chain {
            let joint = &model.joints[j.0];
            let f = &factors[j.0];
            if !joint.kind.is_movable() {
                acc *= joint.origin;
                continue;
            }
            let (dof, multiplier, offset) = match (joint.dof, joint.mimic) {
                (Some(d), _) => (d, 1.0, 0.0),
                (None, Some(m)) => (
                    model.joints[m.joint.0].dof.unwrap_or(0),
                    m.multiplier,
                    m.offset,
                ),
                (None, None) => unreachable!("movable joints are independent or mimic"),
            };
            steps.push(ChainStep {
                pre: acc * f.pre,
                prismatic: joint.kind == JointKind::Prismatic,
                dof,
                multiplier,
                offset,
            });
            acc = match f.post {
                Some(p) => IsometryMatrix3::from_parts(Default::default(), p),
                None => IsometryMatrix3::identity(),
            };
        }
        max_steps = max_steps.max(steps.len());
        paths.push(FramePath { steps, tail: acc });
    }
    model.factors = factors;
    model.paths = paths;
    model.max_steps = max_steps;
}

/// Applies the joint motion `M_z(value)` on the right of `x`.
#[inline(always)]
fn apply_motion(x: &mut IsometryMatrix3<f64>, prismatic: bool, value: f64) {
    if prismatic {
        let z = x.rotation.matrix().column(2).into_owned();
        x.translation.vector += z * value;
    } else {
        let (s, c) = value.sin_cos();
        // R · Rz(θ): only the first two columns change.
        let m = x.rotation.matrix_mut_unchecked();
        let c0 = m.column(0).into_owned();
        let c1 = m.column(1).into_owned();
        m.set_column(0, &(c0 * c + c1 * s));
        m.set_column(1, &(c1 * c - c0 * s));
    }
}

fn check(model: &RobotModel, data: &KinematicsData, q: &[f64]) -> Result<(), KinematicsError> {
    if q.len() != model.nq() {
        return Err(KinematicsError::WrongDimension {
            expected: model.nq(),
            got: q.len(),
        });
    }
    if data.poses.len() != model.links.len() || data.axes.len() < model.max_steps {
        return Err(KinematicsError::DataMismatch {
            expected: model.links.len(),
            got: data.poses.len(),
        });
    }
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(KinematicsError::NonFinite {
            index: i,
            joint: model.joints[model.dofs[i].0].name.clone(),
            value: q[i],
        });
    }
    Ok(())
}

/// Computes the pose of every link for configuration `q` (read them with
/// [`KinematicsData::pose`]).
///
/// ```
/// use astra_robots::{forward_kinematics, KinematicsData};
/// let panda = astra_robots::panda();
/// let mut data = KinematicsData::new(&panda);
/// let q = panda.configuration("ready").unwrap();
/// forward_kinematics(&panda, &mut data, q)?;
/// let flange = data.pose(panda.link_id("panda_link8")?);
/// assert!((flange.translation.vector.z - 0.5902821).abs() < 1e-6);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn forward_kinematics(
    model: &RobotModel,
    data: &mut KinematicsData,
    q: &[f64],
) -> Result<(), KinematicsError> {
    check(model, data, q)?;
    data.poses[model.root.0] = IsometryMatrix3::identity();
    for &jid in &model.topo {
        let j = &model.joints[jid.0];
        let f = &model.factors[jid.0];
        let mut x = data.poses[j.parent.0] * f.pre;
        if j.kind.is_movable() {
            apply_motion(
                &mut x,
                j.kind == JointKind::Prismatic,
                model.joint_value(jid, q),
            );
            if let Some(post) = &f.post {
                x.rotation *= post;
            }
        }
        data.poses[j.child.0] = x;
    }
    Ok(())
}

/// Evaluates the path to `frame`, storing joint axes and origins for a Jacobian.
#[inline]
fn eval_path(
    model: &RobotModel,
    data: &mut KinematicsData,
    q: &[f64],
    frame: LinkId,
    record: bool,
) -> IsometryMatrix3<f64> {
    let path = &model.paths[frame.0];
    let mut x = IsometryMatrix3::identity();
    for (k, s) in path.steps.iter().enumerate() {
        x *= s.pre;
        if record {
            data.axes[k] = x.rotation.matrix().column(2).into_owned();
            data.origins[k] = x.translation.vector;
        }
        apply_motion(&mut x, s.prismatic, s.multiplier * q[s.dof] + s.offset);
    }
    x *= path.tail;
    data.poses[frame.0] = x;
    x
}

/// `X_WF`: the pose of one frame, computing only the joints on its path.
///
/// ```
/// use astra_robots::{frame_pose, KinematicsData};
/// let panda = astra_robots::panda();
/// let mut data = KinematicsData::new(&panda);
/// let tcp = panda.tcp().unwrap();
/// let x = frame_pose(&panda, &mut data, panda.configuration("ready").unwrap(), tcp)?;
/// // At `ready` the TCP points straight down 0.487 m above the base.
/// assert!((x.translation.vector.z - 0.4868821).abs() < 1e-6);
/// assert!((x.rotation.matrix()[(2, 2)] + 1.0).abs() < 1e-9);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn frame_pose(
    model: &RobotModel,
    data: &mut KinematicsData,
    q: &[f64],
    frame: LinkId,
) -> Result<IsometryMatrix3<f64>, KinematicsError> {
    check(model, data, q)?;
    Ok(eval_path(model, data, q, frame, false))
}

/// The geometric Jacobian of `frame` (6 × nq; rows `v_x v_y v_z ω_x ω_y ω_z` of the frame
/// origin, in the axes `reference` chooses) written into `out`, and the frame's pose.
/// Columns of joints that do not move the frame are zero.
///
/// ```
/// use astra_robots::{frame_jacobian, JacobianFrame, KinematicsData};
/// use nalgebra::Matrix6xX;
/// let panda = astra_robots::panda();
/// let mut data = KinematicsData::new(&panda);
/// let mut j = Matrix6xX::zeros(panda.nq());
/// let q = panda.configuration("ready").unwrap();
/// frame_jacobian(&panda, &mut data, q, panda.tcp().unwrap(), JacobianFrame::WorldAligned, &mut j)?;
/// // Joint 1 turns the TCP about the base z axis.
/// assert!((j[(5, 0)] - 1.0).abs() < 1e-12);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn frame_jacobian(
    model: &RobotModel,
    data: &mut KinematicsData,
    q: &[f64],
    frame: LinkId,
    reference: JacobianFrame,
    out: &mut Matrix6xX<f64>,
) -> Result<IsometryMatrix3<f64>, KinematicsError> {
    check(model, data, q)?;
    if out.ncols() != model.nq() {
        return Err(KinematicsError::JacobianShape {
            expected: model.nq(),
            got: out.ncols(),
        });
    }
    let x = eval_path(model, data, q, frame, true);
    let p = x.translation.vector;
    out.fill(0.0);
    let rt = x.rotation.inverse();
    for (k, s) in model.paths[frame.0].steps.iter().enumerate() {
        let a = data.axes[k];
        let (mut lin, mut ang) = if s.prismatic {
            (a * s.multiplier, Vector3::zeros())
        } else {
            (
                a.cross(&(p - data.origins[k])) * s.multiplier,
                a * s.multiplier,
            )
        };
        if reference == JacobianFrame::Local {
            lin = rt * lin;
            ang = rt * ang;
        }
        let mut col = out.column_mut(s.dof);
        col[0] += lin.x;
        col[1] += lin.y;
        col[2] += lin.z;
        col[3] += ang.x;
        col[4] += ang.y;
        col[5] += ang.z;
    }
    Ok(x)
}
