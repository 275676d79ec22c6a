//! Rigid-body dynamics of the kinematic tree: inverse dynamics (the recursive Newton–Euler
//! algorithm), gravity torques, the joint-space mass matrix and the energies, over a
//! preallocated [`DynamicsData`] workspace (nothing is allocated per call).
//!
//! # The maths
//!
//! Every quantity is expressed in world-aligned axes. The forward pass walks the joints in
//! topological order and carries, for each link `C` below joint `j` (parent `P`, world axis
//! `a`, joint rate `q̇_j`, acceleration `q̈_j`; `r = p_C − p_P` between the link origins):
//!
//! ```text
//! revolute   ω_C = ω_P + a q̇_j      ω̇_C = ω̇_P + a q̈_j + ω_P × a q̇_j
//! prismatic  ω_C = ω_P              ω̇_C = ω̇_P
//! every      a_C = a_P + ω̇_P × r + ω_P × (ω_P × r)   (+ a q̈_j + 2 ω_P × a q̇_j, prismatic)
//! ```
//!
//! (a revolute joint's axis passes through its child's origin, so it does not move that
//! origin). The root is fixed and accelerates by `−g`, which puts gravity into every link's
//! inertial force. At the centre of mass `c` (`r_c = c − p_C`) the link needs
//! `F = m (a_C + ω̇ × r_c + ω × (ω × r_c))` and `N = I ω̇ + ω × I ω` (`I` the world-axes
//! inertia about `c`). The backward pass sums, child to parent, the force `f_C` and the moment
//! `n_C` about `p_C` that the parent exerts through the joint:
//! `f_C = F + Σ f_K`, `n_C = N + r_c × F + Σ (n_K + (p_K − p_C) × f_K)`. The joint's torque is
//! `a · n_C` (revolute) or `a · f_C` (prismatic). A mimic joint `q_m = k q_s + c` moves at
//! `k q̇_s` and adds `k τ_m` to the torque of `q_s` (virtual work).
//!
//! So `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)`; [`mass_matrix`] is `M` column by column (`q̇ = 0`,
//! no gravity, `q̈ = e_i`). The tests check all three terms against finite differences of
//! [`kinetic_energy`] and [`potential_energy`] (Lagrange's equations).

use nalgebra::{DMatrix, Point3, Vector3};

use crate::error::{DynamicsError, KinematicsError};
use crate::kinematics::{KinematicsData, forward_kinematics};
use crate::model::{JointId, JointKind, RobotModel};

/// Standard gravity, `(0, 0, −9.81)` m/s² in the root frame (z up), the usual argument of
/// [`inverse_dynamics`] and [`gravity_torques`].
pub const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// Mutable workspace of dynamics queries for one model: the link poses (a
/// [`KinematicsData`]) and every link's velocities, accelerations and joint wrenches. Create it
/// once with [`DynamicsData::new`]; queries allocate nothing.
#[derive(Debug, Clone)]
pub struct DynamicsData {
    kin: KinematicsData,
    omega: Vec<Vector3<f64>>,
    omega_dot: Vec<Vector3<f64>>,
    accel: Vec<Vector3<f64>>,
    velocity: Vec<Vector3<f64>>,
    force: Vec<Vector3<f64>>,
    moment: Vec<Vector3<f64>>,
    /// Scratch for [`mass_matrix`]: zero velocities and a unit acceleration.
    zeros: Vec<f64>,
    unit: Vec<f64>,
    column: Vec<f64>,
}

impl DynamicsData {
    /// A workspace sized for `model`.
    pub fn new(model: &RobotModel) -> Self {
        let n = model.links.len();
        let z = vec![Vector3::zeros(); n];
        Self {
            kin: KinematicsData::new(model),
            omega: z.clone(),
            omega_dot: z.clone(),
            accel: z.clone(),
            velocity: z.clone(),
            force: z.clone(),
            moment: z,
            zeros: vec![0.0; model.nq()],
            unit: vec![0.0; model.nq()],
            column: vec![0.0; model.nq()],
        }
    }

    /// The link poses of the last query (the positions it was evaluated at).
    pub fn kinematics(&self) -> &KinematicsData {
        &self.kin
    }
}

/// The rate of `joint` (`q̇` or `q̈` of its independent joint, times a mimic's multiplier).
fn joint_rate(model: &RobotModel, joint: JointId, v: &[f64]) -> f64 {
    let j = &model.joints[joint.0];
    match (j.dof, j.mimic) {
        (Some(i), _) => v[i],
        (None, Some(m)) => model.joints[m.joint.0]
            .dof
            .map_or(0.0, |s| m.multiplier * v[s]),
        _ => 0.0,
    }
}

/// Checks a vector's length and finiteness.
fn check_vector(model: &RobotModel, what: &'static str, v: &[f64]) -> Result<(), DynamicsError> {
    if v.len() != model.nq() {
        return Err(DynamicsError::WrongDimension {
            what,
            expected: model.nq(),
            got: v.len(),
        });
    }
    if let Some(index) = v.iter().position(|x| !x.is_finite()) {
        return Err(DynamicsError::NonFinite {
            what,
            index,
            value: v[index],
        });
    }
    Ok(())
}

fn check_data(model: &RobotModel, data: &DynamicsData) -> Result<(), DynamicsError> {
    // Either length may be the one that does not fit: name the one that does not.
    if data.omega.len() != model.links.len() {
        return Err(KinematicsError::DataMismatch {
            expected: model.links.len(),
            got: data.omega.len(),
        }
        .into());
    }
    if data.zeros.len() != model.nq() {
        return Err(KinematicsError::DataMismatch {
            expected: model.nq(),
            got: data.zeros.len(),
        }
        .into());
    }
    Ok(())
}

/// Checks the torque output's length.
fn check_output(model: &RobotModel, tau: &[f64]) -> Result<(), DynamicsError> {
    if tau.len() != model.nq() {
        return Err(DynamicsError::WrongDimension {
            what: "torque output",
            expected: model.nq(),
            got: tau.len(),
        });
    }
    Ok(())
}

fn check_gravity(gravity: &Vector3<f64>) -> Result<(), DynamicsError> {
    if let Some(index) = gravity.iter().position(|x| !x.is_finite()) {
        return Err(DynamicsError::NonFinite {
            what: "gravity",
            index,
            value: gravity[index],
        });
    }
    Ok(())
}

/// The forward and backward passes at the poses already in `data.kin`, without checks.
fn rnea(
    model: &RobotModel,
    data: &mut DynamicsData,
    qd: &[f64],
    qdd: &[f64],
    gravity: &Vector3<f64>,
    tau: &mut [f64],
) {
    let DynamicsData {
        kin,
        omega,
        omega_dot,
        accel,
        velocity: _,
        force,
        moment,
        ..
    } = data;
    let poses = kin.poses();
    let root = model.root.0;
    omega[root] = Vector3::zeros();
    omega_dot[root] = Vector3::zeros();
    accel[root] = -gravity;
    // Forward: velocities and accelerations, then each link's own inertial wrench (stored in
    // force/moment, about the link origin).
    for &jid in &model.topo {
        let j = &model.joints[jid.0];
        let (p, c) = (j.parent.0, j.child.0);
        let r = poses[c].translation.vector - poses[p].translation.vector;
        let (w_p, wd_p) = (omega[p], omega_dot[p]);
        let mut a_c = accel[p] + wd_p.cross(&r) + w_p.cross(&w_p.cross(&r));
        let (mut w_c, mut wd_c) = (w_p, wd_p);
        if j.kind.is_movable() {
            let axis = poses[p].rotation * (j.origin.rotation * j.axis.into_inner());
            let (v, a) = (joint_rate(model, jid, qd), joint_rate(model, jid, qdd));
            if j.kind == JointKind::Prismatic {
                a_c += axis * a + w_p.cross(&axis) * (2.0 * v);
            } else {
                w_c += axis * v;
                wd_c += axis * a + w_p.cross(&axis) * v;
            }
        }
        omega[c] = w_c;
        omega_dot[c] = wd_c;
        accel[c] = a_c;
        let (f, n) = match model.links[c].inertial {
            Some(i) => {
                let x = &poses[c];
                let r_c = x.rotation * i.origin.translation.vector;
                let a_com = a_c + wd_c.cross(&r_c) + w_c.cross(&w_c.cross(&r_c));
                let rot = x.rotation * i.origin.rotation;
                let inertia = rot.matrix() * i.inertia * rot.matrix().transpose();
                let f = a_com * i.mass;
                let n = inertia * wd_c + w_c.cross(&(inertia * w_c)) + r_c.cross(&f);
                (f, n)
            }
            None => (Vector3::zeros(), Vector3::zeros()),
        };
        force[c] = f;
        moment[c] = n;
    }
    // Backward: children's wrenches into their parents, the joint torques on the way.
    tau.fill(0.0);
    for &jid in model.topo.iter().rev() {
        let j = &model.joints[jid.0];
        let (p, c) = (j.parent.0, j.child.0);
        let (f, n) = (force[c], moment[c]);
        if j.kind.is_movable() {
            let axis = poses[p].rotation * (j.origin.rotation * j.axis.into_inner());
            let t = if j.kind == JointKind::Prismatic {
                axis.dot(&f)
            } else {
                axis.dot(&n)
            };
            match (j.dof, j.mimic) {
                (Some(i), _) => tau[i] += t,
                (None, Some(m)) => {
                    if let Some(s) = model.joints[m.joint.0].dof {
                        tau[s] += m.multiplier * t;
                    }
                }
                _ => {}
            }
        }
        if p != root {
            let r = poses[c].translation.vector - poses[p].translation.vector;
            force[p] += f;
            moment[p] += n + r.cross(&f);
        }
    }
}

/// Inverse dynamics: the joint torques (N·m, or N for prismatic joints) that give the motion
/// `(q, q̇, q̈)` under `gravity` (the root frame's gravitational acceleration, e.g. [`GRAVITY`]),
/// `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)`, written into `tau` (one per independent joint). The
/// recursive Newton–Euler algorithm, O(links); links without an `<inertial>` weigh nothing.
/// Joint friction and damping are not included.
///
/// ```
/// use astra_robots::{DynamicsData, GRAVITY, inverse_dynamics};
/// let panda = astra_robots::panda();
/// let mut data = DynamicsData::new(&panda);
/// let q = panda.configuration("ready").unwrap();
/// let (qd, qdd) = (vec![0.0; panda.nq()], vec![0.0; panda.nq()]);
/// let mut tau = vec![0.0; panda.nq()];
/// inverse_dynamics(&panda, &mut data, q, &qd, &qdd, &GRAVITY, &mut tau)?;
/// // Holding `ready` still: the shoulder (joint 2) carries the arm's weight, joint 1 (about
/// // the vertical) nothing.
/// assert!(tau[1].abs() > 1.0 && tau[0].abs() < 1e-9);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[allow(clippy::too_many_arguments)]
pub fn inverse_dynamics(
    model: &RobotModel,
    data: &mut DynamicsData,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    gravity: &Vector3<f64>,
    tau: &mut [f64],
) -> Result<(), DynamicsError> {
    check_data(model, data)?;
    check_vector(model, "joint velocity", qd)?;
    check_vector(model, "joint acceleration", qdd)?;
    check_gravity(gravity)?;
    check_output(model, tau)?;
    forward_kinematics(model, &mut data.kin, q)?;
    rnea(model, data, qd, qdd, gravity, tau);
    Ok(())
}

/// The torques that hold the robot still at `q` against `gravity`: [`inverse_dynamics`] with
/// `q̇ = q̈ = 0`, i.e. `∂V/∂q` of [`potential_energy`].
pub fn gravity_torques(
    model: &RobotModel,
    data: &mut DynamicsData,
    q: &[f64],
    gravity: &Vector3<f64>,
    tau: &mut [f64],
) -> Result<(), DynamicsError> {
    check_data(model, data)?;
    check_gravity(gravity)?;
    check_output(model, tau)?;
    forward_kinematics(model, &mut data.kin, q)?;
    let zeros = std::mem::take(&mut data.zeros);
    rnea(model, data, &zeros, &zeros, gravity, tau);
    data.zeros = zeros;
    Ok(())
}

/// The joint-space mass matrix `M(q)` (nq × nq, symmetric positive definite where every
/// joint moves some mass) into `out`, one [`inverse_dynamics`] pass per column (`q̇ = 0`, no
/// gravity, `q̈ = e_i`): O(nq · links), allocation-free.
pub fn mass_matrix(
    model: &RobotModel,
    data: &mut DynamicsData,
    q: &[f64],
    out: &mut DMatrix<f64>,
) -> Result<(), DynamicsError> {
    let n = model.nq();
    if out.nrows() != n || out.ncols() != n {
        return Err(DynamicsError::WrongDimension {
            what: "mass matrix output",
            expected: n,
            got: if out.nrows() != n {
                out.nrows()
            } else {
                out.ncols()
            },
        });
    }
    check_data(model, data)?;
    forward_kinematics(model, &mut data.kin, q)?;
    let (zeros, mut unit, mut column) = (
        std::mem::take(&mut data.zeros),
        std::mem::take(&mut data.unit),
        std::mem::take(&mut data.column),
    );
    for i in 0..n {
        unit.fill(0.0);
        unit[i] = 1.0;
        rnea(model, data, &zeros, &unit, &Vector3::zeros(), &mut column);
        for (r, v) in column.iter().enumerate() {
            out[(r, i)] = *v;
        }
    }
    (data.zeros, data.unit, data.column) = (zeros, unit, column);
    Ok(())
}

/// The kinetic energy `½ Σ (m v_c² + ωᵀ I ω)` (J) of every link moving at `(q, q̇)`.
pub fn kinetic_energy(
    model: &RobotModel,
    data: &mut DynamicsData,
    q: &[f64],
    qd: &[f64],
) -> Result<f64, DynamicsError> {
    check_data(model, data)?;
    check_vector(model, "joint velocity", qd)?;
    forward_kinematics(model, &mut data.kin, q)?;
    let DynamicsData {
        kin,
        omega,
        velocity,
        ..
    } = data;
    let poses = kin.poses();
    omega[model.root.0] = Vector3::zeros();
    velocity[model.root.0] = Vector3::zeros();
    let mut energy = 0.0;
    for &jid in &model.topo {
        let j = &model.joints[jid.0];
        let (p, c) = (j.parent.0, j.child.0);
        let r = poses[c].translation.vector - poses[p].translation.vector;
        let mut v_c = velocity[p] + omega[p].cross(&r);
        let mut w_c = omega[p];
        if j.kind.is_movable() {
            let axis = poses[p].rotation * (j.origin.rotation * j.axis.into_inner());
            let v = joint_rate(model, jid, qd);
            if j.kind == JointKind::Prismatic {
                v_c += axis * v;
            } else {
                w_c += axis * v;
            }
        }
        omega[c] = w_c;
        velocity[c] = v_c;
        if let Some(i) = model.links[c].inertial {
            let x = &poses[c];
            let v_com = v_c + w_c.cross(&(x.rotation * i.origin.translation.vector));
            let rot = x.rotation * i.origin.rotation;
            let w_local = rot.inverse() * w_c;
            energy += 0.5 * (i.mass * v_com.norm_squared() + w_local.dot(&(i.inertia * w_local)));
        }
    }
    Ok(energy)
}

/// The potential energy `−Σ m gᵀ c` (J) of every link's centre of mass `c` at `q` under
/// `gravity` (zero at the root's origin).
pub fn potential_energy(
    model: &RobotModel,
    data: &mut DynamicsData,
    q: &[f64],
    gravity: &Vector3<f64>,
) -> Result<f64, DynamicsError> {
    check_data(model, data)?;
    check_gravity(gravity)?;
    forward_kinematics(model, &mut data.kin, q)?;
    let poses = data.kin.poses();
    Ok(model
        .links
        .iter()
        .enumerate()
        .filter_map(|(l, link)| link.inertial.map(|i| (l, i)))
        .map(|(l, i)| {
            let c = poses[l] * Point3::from(i.origin.translation.vector);
            -i.mass * gravity.dot(&c.coords)
        })
        .sum())
}
