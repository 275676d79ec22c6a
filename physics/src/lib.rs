//! # astra-physics
//!
//! The Panda, its hand and tabletop objects simulated in rapier3d: where planned motions meet
//! contact. So far: the world built from a [`RobotModel`] and a [`Scene`], the arm as a
//! reduced-coordinate multibody on a fixed base with the URDF inertials and collision shapes,
//! joint PD motors bounded by the effort limits with gravity compensation, fixed-step,
//! deterministic stepping with divergence detection, and joint-state / object-pose sensing.
//!
//! # Conventions
//!
//! Z up (rapier's default gravity is −Y; it is set to `(0, 0, −9.81)`), SI units, the robot's
//! base frame is the world frame. The simulation runs in f32 (rapier3d's default build); the
//! interface is f64 like the rest of the workspace.
//!
//! # Joint control
//!
//! Every movable joint has a force-based motor: `τ = k (q* − q) + d (q̇* − q̇)`, clamped to the
//! joint's effort limit. With gravity compensation the commanded position is shifted by
//! `τ_g(q)/k`, where `τ_g = Σ_links J_comᵀ m g` is the torque that holds the arm against
//! gravity (computed from the model's kinematics and inertials each step), so the motor adds
//! exactly `τ_g` while it is not saturated and tracking does not sag.

pub mod camera;

pub use camera::{Camera, Frame, ImageError, save_gif};

use astra_control::{Scene, SceneBody};
use astra_robots::geometry::to_parry_pose;
use astra_robots::{
    Geometry, JacobianFrame, JointKind, KinematicsData, LinkId, RobotModel, forward_kinematics,
    frame_jacobian,
};
use nalgebra::{IsometryMatrix3, Matrix3, Matrix6xX, Rotation3, Translation3, Vector3};
use rapier3d::prelude::*;

/// The collision group of the robot's colliders.
const ROBOT_GROUP: Group = Group::GROUP_1;

/// Options of a [`Sim`].
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Fixed step (s).
    pub dt: f64,
    /// Solver substeps per step (rapier's `num_solver_iterations`; each recomputes the
    /// multibody's mass matrix, which dominates the step time).
    pub solver_iterations: usize,
    /// PGS iterations inside each substep (cheap: contacts and joints only).
    pub pgs_iterations: usize,
    /// Solve friction in the stabilisation pass too: without it a grasped cube creeps out of
    /// the fingers, several times as far over the carry test (`tests/grasp.rs` guards it;
    /// `tests/report.rs` measures it, BENCHMARKS.md "Physics accuracy" has the numbers).
    pub friction_in_bias_pass: bool,
    /// Motor stiffness per configuration index (N·m/rad or N/m); `None`: [`default_gains`].
    pub stiffness: Option<Vec<f64>>,
    /// Motor damping per configuration index; `None`: [`default_gains`].
    pub damping: Option<Vec<f64>>,
    /// Add the gravity torque to the motors.
    pub gravity_compensation: bool,
    /// Add the inertial torque of the commanded acceleration, `M(q) q̈*` (velocity-product
    /// terms left to the feedback), when commands carry accelerations.
    pub inertia_feedforward: bool,
    /// Friction of the robot's colliders (the fingers' matters most).
    pub robot_friction: f64,
    /// Let objects at rest sleep (rapier skips them until something touches them). Off, every
    /// object is integrated every step: the worst case, which the step bench also reports.
    pub objects_can_sleep: bool,
    /// Distance (m) within which rapier creates speculative contacts (its default is 2 cm).
    /// Every convex part that close to another body costs a contact constraint per step, so
    /// the bowls, plates and mugs of a tabletop (16 wall slabs each, all within 2 cm of the
    /// table) make rapier's default expensive; objects also have CCD.
    pub prediction_distance: f64,
    /// Stiffness of the contacts of the gripper's fingers (with the objects they squeeze and
    /// anything else they touch), as a multiple of rapier's. Rapier's soft contacts scale with
    /// the bodies' masses, so at 20 N its own stiffness lets the 15 g fingers sink millimetres
    /// into a light object, and a thin or long one then turns out of the hand as it is
    /// carried. Values above 1 scale the penetration the solver sees in those contacts (a
    /// contact-modification hook), so it pushes back that much harder at the same depth; 1
    /// leaves rapier's contacts as they are. The default, 4, keeps a 40 mm, 50 g bar in the
    /// hand with the pads close to its faces (`tests/grasp.rs` guards it; the widths per
    /// stiffness are in BENCHMARKS.md "Physics accuracy", from `tests/report.rs`).
    pub finger_contact_stiffness: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            dt: 0.001,
            solver_iterations: 2,
            pgs_iterations: 8,
            friction_in_bias_pass: true,
            stiffness: None,
            damping: None,
            gravity_compensation: true,
            inertia_feedforward: true,
            robot_friction: 1.0,
            objects_can_sleep: true,
            prediction_distance: 0.004,
            finger_contact_stiffness: 4.0,
        }
    }
}

/// The contact hook of [`SimOptions::finger_contact_stiffness`]: penetrating solver contacts
/// of finger colliders (the only colliders with the hook active) have their depth scaled.
/// Rapier bakes a changed depth into the contact's anchors, so the solver pushes as if the
/// bodies overlapped that much.
struct FingerContacts {
    stiffness: f32,
}

impl PhysicsHooks for FingerContacts {
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        if let Some(rigid) = context.rigid_mut() {
            for c in rigid.solver_contacts.iter_mut() {
                if c.dist < 0.0 {
                    c.dist *= self.stiffness;
                }
            }
        }
    }
}

/// Height (m, base frame) below which an object counts as fallen out of the world.
const LOST_BELOW: f64 = -2.0;

/// A scene body's colliders relative to its rigid body: the body's shape, or one collider per
/// convex part of a compound (rapier resolves many colliders on one body more robustly than
/// one compound collider with many thin parts, which sank into the table), each with its share
/// of the body's mass by volume.
fn collider_parts(b: &SceneBody) -> Vec<(Pose, SharedShape, f64)> {
    if !matches!(b.geometry, Geometry::Compound { .. }) {
        return vec![(Pose::IDENTITY, b.shape.clone(), 1.0)];
    }
    let parts: Vec<(Pose, SharedShape)> = match b.shape.as_compound() {
        Some(c) => c.shapes().to_vec(),
        None => vec![(Pose::IDENTITY, b.shape.clone())],
    };
    let volumes: Vec<f64> = parts
        .iter()
        .map(|(_, s)| s.mass_properties(1.0).mass() as f64)
        .collect();
    let total: f64 = volumes.iter().sum();
    parts
        .into_iter()
        .zip(volumes)
        .map(|((at, shape), v)| {
            let share = if total > 0.0 { v / total } else { 0.0 };
            (at, shape, share)
        })
        .collect()
}

/// Stiffness and damping for a model: stiff on the big joints, softer on the wrist and
/// fingers (per unit of the effort limit, critically damped for about 1 kg·m² on the arm).
pub fn default_gains(model: &RobotModel) -> (Vec<f64>, Vec<f64>) {
    let mut k = Vec::new();
    let mut d = Vec::new();
    for i in 0..model.nq() {
        let l = model.dof_limits(i);
        let prismatic = model.joint(model.dof_joints()[i]).kind == JointKind::Prismatic;
        if prismatic {
            k.push(2000.0);
            d.push(60.0);
        } else {
            // Stiffness in proportion to the effort limit: 87 N·m joints get 3000 N·m/rad.
            let ki = 3000.0 * l.effort / 87.0;
            k.push(ki);
            d.push(2.0 * ki.sqrt());
        }
    }
    (k, d)
}

/// Errors of the simulation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// An option out of range.
    #[error("invalid option: {0}")]
    Options(String),
    /// A configuration or command of the wrong length or not finite.
    #[error("{what}: {reason}")]
    BadInput {
        /// Which input.
        what: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The model cannot be simulated (e.g. a link without mass that a joint moves).
    #[error("model: {0}")]
    Model(String),
    /// The state became NaN or exploded.
    #[error("the simulation diverged at t = {t:.4} s: {what}")]
    Diverged {
        /// Simulated time.
        t: f64,
        /// What was found.
        what: String,
    },
}

/// One configuration index's joint in the multibody.
#[derive(Debug, Clone)]
struct DofJoint {
    handle: MultibodyJointHandle,
    axis: JointAxis,
    /// Index of the joint's coordinate in rapier's spatial coordinates.
    coord: usize,
    /// Mimic joints driven by this index.
    mimics: Vec<Mimic>,
}

/// A joint that mimics a configuration index: `q = multiplier · q[dof] + offset`.
#[derive(Debug, Clone, Copy)]
struct Mimic {
    handle: MultibodyJointHandle,
    axis: JointAxis,
    /// Index of the joint's coordinate in rapier's spatial coordinates.
    coord: usize,
    multiplier: f64,
    offset: f64,
}

/// An external force on a robot link for some steps ([`Sim::push_link`]).
#[derive(Debug, Clone, Copy)]
struct LinkPush {
    /// The link's body.
    body: RigidBodyHandle,
    /// The force (N, world frame, at the body's centre of mass).
    force: Vector3<f64>,
    /// Steps it still lasts.
    steps_left: usize,
}

/// A simulated robot in a scene.
pub struct Sim {
    world: PhysicsWorld,
    model: RobotModel,
    dofs: Vec<DofJoint>,
    /// Rigid body of each link (links joined by fixed joints share one) and `X_BL`.
    link_bodies: Vec<(RigidBodyHandle, IsometryMatrix3<f64>)>,
    objects: Vec<(String, RigidBodyHandle)>,
    stiffness: Vec<f64>,
    damping: Vec<f64>,
    gravity_compensation: bool,
    target_q: Vec<f64>,
    target_qd: Vec<f64>,
    target_qdd: Vec<f64>,
    inertia_feedforward: bool,
    kin: KinematicsData,
    jac: Matrix6xX<f64>,
    jac_ahead: Matrix6xX<f64>,
    q_ahead: Vec<f64>,
    tau_g: Vec<f64>,
    time: f64,
    steps: u64,
    dt: f64,
    /// Colliders of each link (indexed by link).
    link_colliders: Vec<Vec<ColliderHandle>>,
    /// Each object's colliders (one per convex part of a compound).
    object_colliders: Vec<Vec<ColliderHandle>>,
    /// Objects that fell out of the world, in the order they did.
    lost: Vec<String>,
    /// External forces on robot links still being applied ([`Sim::push_link`]).
    link_pushes: Vec<LinkPush>,
    gripper: Option<Gripper>,
    finger_contacts: FingerContacts,
    /// Colour of every collider, for cameras.
    colors: std::collections::HashMap<ColliderHandle, [f32; 3]>,
}

/// The gripper: the configuration index of its (coupled) fingers and their links.
#[derive(Debug, Clone)]
struct Gripper {
    dof: usize,
    /// Finger links: the one driven by `dof` and its mimics.
    fingers: Vec<LinkId>,
    /// Width per unit of `dof` (2 for two fingers mirroring each other).
    width_per_unit: f64,
    max_width: f64,
    mode: GripperMode,
    /// The position target the fingers are moving towards (rate-limited).
    target: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum GripperMode {
    /// Position control towards `width` at `speed`.
    Move { width: f64, speed: f64 },
    /// Closing at `speed` with at most `force`, expecting `width` ± epsilons.
    Grasp {
        width: f64,
        speed: f64,
        force: f64,
        epsilon_inner: f64,
        epsilon_outer: f64,
    },
}

/// The gripper's state, like libfranka's `GripperState`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperStatus {
    /// Opening between the fingers (m).
    pub width: f64,
    /// The largest opening (m).
    pub max_width: f64,
    /// Whether a grasp holds something: a grasp command is active, the width is within
    /// `[width − ε_inner, width + ε_outer]` of the commanded one, and an object touches both
    /// fingers.
    pub is_grasped: bool,
}

impl std::fmt::Debug for Sim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sim")
            .field("time", &self.time)
            .field("steps", &self.steps)
            .field("objects", &self.objects.len())
            .finish()
    }
}

fn iso(x: &IsometryMatrix3<f64>) -> Pose {
    to_parry_pose(x)
}

fn vec3(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// The rotation taking the x axis onto `a`.
fn x_onto(a: &Vector3<f64>) -> Rotation3<f64> {
    Rotation3::rotation_between(&Vector3::x(), a).unwrap_or_else(|| {
        // a = −x: half a turn about z.
        Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    })
}

impl Sim {
    /// A simulation of `model` in `scene` starting at rest at `q0` (full configuration).
    ///
    /// ```
    /// use astra_physics::{Sim, SimOptions};
    /// let panda = astra_robots::panda();
    /// let ready = panda.configuration("ready").unwrap().to_vec();
    /// let mut sim = Sim::new(&panda, &astra_control::Scene::default(), &ready, &SimOptions::default())?;
    /// for _ in 0..100 {
    ///     sim.step()?;
    /// }
    /// // Gravity compensation holds the arm where it was.
    /// assert!((sim.joint_positions()[1] - ready[1]).abs() < 1e-3);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(
        model: &RobotModel,
        scene: &Scene,
        q0: &[f64],
        options: &SimOptions,
    ) -> Result<Self, SimError> {
        if !(options.dt.is_finite() && options.dt > 0.0 && options.dt <= 0.01) {
            return Err(SimError::Options(format!(
                "dt must be in (0, 0.01] s, got {}",
                options.dt
            )));
        }
        if options.solver_iterations == 0 || options.pgs_iterations == 0 {
            return Err(SimError::Options(
                "solver_iterations and pgs_iterations must be ≥ 1".into(),
            ));
        }
        if !(options.finger_contact_stiffness.is_finite()
            && options.finger_contact_stiffness >= 1.0)
        {
            return Err(SimError::Options(format!(
                "finger_contact_stiffness must be ≥ 1, got {}",
                options.finger_contact_stiffness
            )));
        }
        let nq = model.nq();
        check_vector("start configuration", q0, nq)?;
        let (k_default, d_default) = default_gains(model);
        let stiffness = options.stiffness.clone().unwrap_or(k_default);
        let damping = options.damping.clone().unwrap_or(d_default);
        if stiffness.len() != nq || damping.len() != nq {
            return Err(SimError::Options(format!(
                "stiffness and damping need {nq} values"
            )));
        }
        if stiffness
            .iter()
            .chain(&damping)
            .any(|v| !v.is_finite() || *v < 0.0)
        {
            return Err(SimError::Options(
                "stiffness and damping must be finite and non-negative".into(),
            ));
        }
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = options.dt as f32;
        world.integration_parameters.num_solver_iterations = options.solver_iterations;
        world.integration_parameters.num_internal_pgs_iterations = options.pgs_iterations;
        world.integration_parameters.friction_in_bias_pass = options.friction_in_bias_pass;
        world.integration_parameters.normalized_prediction_distance =
            options.prediction_distance as f32 / world.integration_parameters.length_unit;

        // Bodies: one per link that a movable joint moves (or the root); fixed children merge.
        let mut kin = KinematicsData::new(model);
        forward_kinematics(model, &mut kin, q0).map_err(|e| SimError::BadInput {
            what: "start configuration",
            reason: e.to_string(),
        })?;
        let n_links = model.links().len();
        let mut owner: Vec<Option<(LinkId, IsometryMatrix3<f64>)>> = vec![None; n_links];
        let order = topological_links(model);
        for &l in &order {
            owner[l.0] = Some(match model.link(l).parent_joint {
                None => (l, IsometryMatrix3::identity()),
                Some(j) => {
                    let joint = model.joint(j);
                    if joint.kind.is_movable() {
                        (l, IsometryMatrix3::identity())
                    } else {
                        let (b, x_bp) = owner[joint.parent.0]
                            .ok_or_else(|| SimError::Model("links out of order".into()))?;
                        (b, x_bp * joint.origin)
                    }
                }
            });
        }
        // Mass properties and colliders per body.
        let mut handles: Vec<Option<RigidBodyHandle>> = vec![None; n_links];
        for &l in &order {
            let (b, _) = owner[l.0].expect("assigned above");
            if b != l {
                continue;
            }
            let mut mass = MassProperties::default();
            let mut any = false;
            for &m in &order {
                let (bm, x_bm) = owner[m.0].expect("assigned above");
                if bm != l {
                    continue;
                }
                if let Some(inertial) = model.link(m).inertial {
                    let x = x_bm * inertial.origin;
                    let r = x.rotation.matrix();
                    let inertia_b: Matrix3<f64> = r * inertial.inertia * r.transpose();
                    let c = x.translation.vector;
                    let mat = rapier3d::math::Matrix::from_cols_array(&[
                        inertia_b[(0, 0)] as f32,
                        inertia_b[(1, 0)] as f32,
                        inertia_b[(2, 0)] as f32,
                        inertia_b[(0, 1)] as f32,
                        inertia_b[(1, 1)] as f32,
                        inertia_b[(2, 1)] as f32,
                        inertia_b[(0, 2)] as f32,
                        inertia_b[(1, 2)] as f32,
                        inertia_b[(2, 2)] as f32,
                    ]);
                    mass +=
                        MassProperties::with_inertia_matrix(vec3(&c), inertial.mass as f32, mat);
                    any = true;
                }
            }
            let root = model.link(l).parent_joint.is_none();
            if !root && !any {
                return Err(SimError::Model(format!(
                    "link `{}` is moved by a joint but has no inertial",
                    model.link(l).name
                )));
            }
            let builder = if root {
                RigidBodyBuilder::fixed()
            } else {
                RigidBodyBuilder::dynamic()
                    .additional_mass_properties(mass)
                    .can_sleep(false)
            };
            let h = world.insert_body(builder.pose(iso(kin.pose(l))));
            handles[l.0] = Some(h);
        }
        let mut link_bodies = Vec::with_capacity(n_links);
        for o in &owner {
            let (b, x) = o.ok_or_else(|| SimError::Model("a link is not in the tree".into()))?;
            let h = handles[b.0].ok_or_else(|| SimError::Model("a body is missing".into()))?;
            link_bodies.push((h, x));
        }
        let mut link_colliders = vec![Vec::new(); n_links];
        for c in model.collision_shapes() {
            let (h, x_bl) = link_bodies[c.link.0];
            // The robot's links never push each other (their coarse capsules overlap at the
            // joints and between link1 and link3); they touch everything else.
            let groups = InteractionGroups::new(
                ROBOT_GROUP,
                Group::ALL.difference(ROBOT_GROUP),
                InteractionTestMode::And,
            );
            let collider = ColliderBuilder::new(c.shape.clone())
                .position(iso(&(x_bl * c.origin)))
                .density(0.0)
                .friction(options.robot_friction as f32)
                .collision_groups(groups);
            let ch = world.insert_collider(collider, Some(h));
            link_colliders[c.link.0].push(ch);
        }
        // Joints.
        let mut by_joint: Vec<Option<(MultibodyJointHandle, JointAxis, usize)>> =
            vec![None; model.joints().len()];
        for &l in &order {
            let Some(j) = model.link(l).parent_joint else {
                continue;
            };
            let joint = model.joint(j);
            if !joint.kind.is_movable() {
                continue;
            }
            let (parent_body, x_bp) = link_bodies[joint.parent.0];
            let child_body = link_bodies[l.0].0;
            let r_a = x_onto(&joint.axis.into_inner());
            let frame1 =
                x_bp * joint.origin * IsometryMatrix3::from_parts(Translation3::identity(), r_a);
            let frame2 = IsometryMatrix3::from_parts(Translation3::identity(), r_a);
            let prismatic = joint.kind == JointKind::Prismatic;
            let (mask, axis, coord) = if prismatic {
                (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX, 0)
            } else {
                (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX, 3)
            };
            let limits = joint.limits;
            let mut builder = GenericJointBuilder::new(mask)
                .local_frame1(iso(&frame1))
                .local_frame2(iso(&frame2))
                .contacts_enabled(false)
                .motor_model(axis, MotorModel::ForceBased);
            if let Some(l) = limits {
                if joint.kind != JointKind::Continuous {
                    builder = builder.limits(axis, [l.lower as f32, l.upper as f32]);
                }
                builder = builder.motor_max_force(axis, l.effort as f32);
            }
            let h = world
                .multibody_joints
                .insert(parent_body, child_body, builder, true)
                .ok_or_else(|| SimError::Model(format!("rapier refused joint `{}`", joint.name)))?;
            by_joint[j.0] = Some((h, axis, coord));
        }
        // Configuration indices and mimic joints.
        let mut dofs = Vec::with_capacity(nq);
        for &jid in model.dof_joints() {
            let (handle, axis, coord) = by_joint[jid.0]
                .ok_or_else(|| SimError::Model("an independent joint is not movable".into()))?;
            dofs.push(DofJoint {
                handle,
                axis,
                coord,
                mimics: Vec::new(),
            });
        }
        for (ji, joint) in model.joints().iter().enumerate() {
            if let (Some(m), Some((h, axis, coord))) = (joint.mimic, by_joint[ji])
                && let Some(d) = model.joint(m.joint).dof
            {
                dofs[d].mimics.push(Mimic {
                    handle: h,
                    axis,
                    coord,
                    multiplier: m.multiplier,
                    offset: m.offset,
                });
            }
        }
        let mut sim = Self {
            world,
            model: model.clone(),
            dofs,
            link_bodies,
            objects: Vec::new(),
            stiffness,
            damping,
            gravity_compensation: options.gravity_compensation,
            target_q: q0.to_vec(),
            target_qd: vec![0.0; nq],
            target_qdd: vec![0.0; nq],
            inertia_feedforward: options.inertia_feedforward,
            kin,
            jac: Matrix6xX::zeros(nq),
            jac_ahead: Matrix6xX::zeros(nq),
            q_ahead: vec![0.0; nq],
            tau_g: vec![0.0; nq],
            time: 0.0,
            steps: 0,
            dt: options.dt,
            link_colliders,
            object_colliders: Vec::new(),
            lost: Vec::new(),
            link_pushes: Vec::new(),
            gripper: None,
            finger_contacts: FingerContacts {
                stiffness: options.finger_contact_stiffness as f32,
            },
            colors: std::collections::HashMap::new(),
        };
        // Panda colours: white arm, dark hand and fingers.
        for (li, cs) in sim.link_colliders.iter().enumerate() {
            let name = &model.link(LinkId(li)).name;
            let c = if name.contains("hand") || name.contains("finger") {
                [0.25, 0.25, 0.27]
            } else {
                [0.92, 0.92, 0.92]
            };
            for h in cs {
                sim.colors.insert(*h, c);
            }
        }
        sim.gripper = find_gripper(model, &sim.dofs, q0);
        if let Some(g) = &sim.gripper
            && options.finger_contact_stiffness > 1.0
        {
            for f in &g.fingers {
                for h in &sim.link_colliders[f.0] {
                    if let Some(c) = sim.world.colliders.get_mut(*h) {
                        c.set_active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS);
                    }
                }
            }
        }
        if let Some(g) = &sim.gripper {
            // Couple the mimic fingers exactly (rapier3d-urdf would ignore <mimic>).
            let src = sim.dofs[g.dof].clone();
            for &Mimic {
                handle: h,
                coord,
                multiplier: mult,
                offset: off,
                ..
            } in &src.mimics
            {
                let l1 = sim.world.multibody_joints.get(src.handle).map(|(_, l)| l);
                let l2 = sim.world.multibody_joints.get(h).map(|(_, l)| l);
                if let (Some(l1), Some(l2), Some((mb, _))) =
                    (l1, l2, sim.world.multibody_joints.get_mut(h))
                {
                    mb.add_dof_coupling(rapier3d::dynamics::MultibodyDofCoupling {
                        link1: l1,
                        dof1: 0,
                        axis1: src.coord,
                        link2: l2,
                        dof2: 0,
                        axis2: coord,
                        coeff: mult as f32,
                        offset: off as f32,
                    });
                }
            }
        }
        sim.set_joint_positions(q0)?;
        // The scene.
        for b in &scene.obstacles {
            let h = sim
                .world
                .insert_body(RigidBodyBuilder::fixed().pose(iso(&b.pose)));
            for (at, shape, _) in collider_parts(b) {
                let ch = sim.world.insert_collider(
                    ColliderBuilder::new(shape)
                        .position(at)
                        .friction(b.friction as f32)
                        .restitution(b.restitution as f32),
                    Some(h),
                );
                sim.colors.insert(ch, color_of(b.color, [0.6, 0.6, 0.6]));
            }
        }
        for b in &scene.objects {
            let h = sim.world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(iso(&b.pose))
                    .ccd_enabled(true)
                    .can_sleep(options.objects_can_sleep),
            );
            let mass = b.mass.unwrap_or(0.1);
            let mut handles = Vec::new();
            for (at, shape, share) in collider_parts(b) {
                let ch = sim.world.insert_collider(
                    ColliderBuilder::new(shape)
                        .position(at)
                        .mass((mass * share) as f32)
                        .friction(b.friction as f32)
                        .restitution(b.restitution as f32),
                    Some(h),
                );
                sim.colors.insert(ch, color_of(b.color, [0.8, 0.3, 0.3]));
                handles.push(ch);
            }
            sim.objects.push((b.name.clone(), h));
            sim.object_colliders.push(handles);
        }
        sim.apply_targets()?;
        Ok(sim)
    }

    /// Puts the multibody at `q` (at rest), e.g. for the start.
    fn set_joint_positions(&mut self, q: &[f64]) -> Result<(), SimError> {
        let Some(first) = self.dofs.first() else {
            return Ok(());
        };
        let Some((mb, _)) = self.world.multibody_joints.get_mut(first.handle) else {
            return Err(SimError::Model("the arm has no multibody".into()));
        };
        let mut disp = vec![0.0f32; mb.ndofs()];
        // Each joint's generalized coordinate lives at its link's assembly id.
        let mut entries = Vec::new();
        for (d, dj) in self.dofs.iter().enumerate() {
            entries.push((dj.handle, q[d]));
            for m in &dj.mimics {
                entries.push((m.handle, m.multiplier * q[d] + m.offset));
            }
        }
        for (h, value) in entries {
            let Some((mb2, link)) = self.world.multibody_joints.get(h) else {
                continue;
            };
            let id = mb2.link(link).map(|l| l.assembly_id()).unwrap_or(0);
            if id < disp.len() {
                disp[id] = value as f32;
            }
        }
        let Some((mb, _)) = self.world.multibody_joints.get_mut(first.handle) else {
            return Err(SimError::Model("the arm has no multibody".into()));
        };
        mb.apply_displacements(&disp);
        mb.forward_kinematics(&self.world.bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, false);
        Ok(())
    }

    /// Commands joint position and velocity targets (full configuration; mimic joints follow
    /// their source).
    pub fn command(&mut self, q: &[f64], qd: &[f64]) -> Result<(), SimError> {
        self.set_command(q, qd, None)
    }

    /// Commands positions, velocities and the accelerations of the reference motion (used by
    /// the inertial feed-forward).
    pub fn command_with_acceleration(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
    ) -> Result<(), SimError> {
        self.set_command(q, qd, Some(qdd))
    }

    fn set_command(&mut self, q: &[f64], qd: &[f64], qdd: Option<&[f64]>) -> Result<(), SimError> {
        let nq = self.model.nq();
        check_vector("commanded q", q, nq)?;
        check_vector("commanded qd", qd, nq)?;
        if let Some(a) = qdd {
            check_vector("commanded qdd", a, nq)?;
        }
        self.target_q.copy_from_slice(q);
        self.target_qd.copy_from_slice(qd);
        match qdd {
            Some(a) => self.target_qdd.copy_from_slice(a),
            None => self.target_qdd.fill(0.0),
        }
        self.apply_targets()
    }

    /// Writes the motor targets (with the gravity torque folded in).
    fn apply_targets(&mut self) -> Result<(), SimError> {
        if self.gravity_compensation || self.inertia_feedforward {
            let q = self.joint_positions();
            self.feedforward_torques(&q)?;
        } else {
            self.tau_g.fill(0.0);
        }
        let gripper_dof = self.gripper.as_ref().map(|g| g.dof);
        for d in 0..self.dofs.len() {
            if Some(d) == gripper_dof {
                continue;
            }
            let k = self.stiffness[d];
            let shift = if k > 0.0 { self.tau_g[d] / k } else { 0.0 };
            let target = self.target_q[d] + shift;
            let (h, axis) = (self.dofs[d].handle, self.dofs[d].axis);
            if let Some((mb, link)) = self.world.multibody_joints.get_mut(h)
                && let Some(l) = mb.link_mut(link)
            {
                l.joint.data.set_motor(
                    axis,
                    target as f32,
                    self.target_qd[d] as f32,
                    k as f32,
                    self.damping[d] as f32,
                );
            }
            for m in 0..self.dofs[d].mimics.len() {
                let Mimic {
                    handle: h,
                    axis,
                    multiplier: mult,
                    offset: off,
                    ..
                } = self.dofs[d].mimics[m];
                if let Some((mb, link)) = self.world.multibody_joints.get_mut(h)
                    && let Some(l) = mb.link_mut(link)
                {
                    l.joint.data.set_motor(
                        axis,
                        (mult * target + off) as f32,
                        (mult * self.target_qd[d]) as f32,
                        k as f32,
                        self.damping[d] as f32,
                    );
                }
            }
        }
        Ok(())
    }

    /// Drives the fingers for the current gripper mode (called every step).
    fn apply_gripper(&mut self) {
        let Some(g) = self.gripper.as_mut() else {
            return;
        };
        let d = g.dof;
        let dj = &self.dofs[d];
        let (k, damp) = (self.stiffness[d], self.damping[d]);
        let Some((mb, link)) = self.world.multibody_joints.get_mut(dj.handle) else {
            return;
        };
        let Some(l) = mb.link_mut(link) else {
            return;
        };
        let q = l.joint.coords()[dj.coord] as f64;
        let effort = self.model.dof_limits(d).effort;
        match g.mode {
            GripperMode::Move { width, speed } => {
                // A position target that moves at `speed` towards the commanded width.
                let goal = (width / g.width_per_unit).clamp(0.0, g.max_width / g.width_per_unit);
                let step = speed / g.width_per_unit * self.dt;
                g.target += (goal - g.target).clamp(-step, step);
                let v = if (goal - g.target).abs() > 0.0 {
                    (goal - g.target).signum() * speed / g.width_per_unit
                } else {
                    0.0
                };
                l.joint
                    .data
                    .set_motor(dj.axis, g.target as f32, v as f32, k as f32, damp as f32);
                l.joint.data.set_motor_max_force(dj.axis, effort as f32);
            }
            GripperMode::Grasp { speed, force, .. } => {
                // Close at `speed` pushing with at most `force` per finger.
                let v = -speed / g.width_per_unit;
                l.joint
                    .data
                    .set_motor(dj.axis, q as f32, v as f32, 0.0, (10.0 * effort) as f32);
                l.joint
                    .data
                    .set_motor_max_force(dj.axis, force.min(effort) as f32);
            }
        }
    }

    /// Moves the fingers to `width` (m) at `speed` (m/s), like the Franka Hand's `move`.
    pub fn gripper_move(&mut self, width: f64, speed: f64) -> Result<(), SimError> {
        let g = self
            .gripper
            .as_mut()
            .ok_or_else(|| SimError::Model("the robot has no gripper".into()))?;
        if !(width.is_finite()
            && (0.0..=g.max_width + 1e-9).contains(&width)
            && speed.is_finite()
            && speed > 0.0)
        {
            return Err(SimError::BadInput {
                what: "gripper move",
                reason: format!(
                    "width {width} must be in [0, {}] and speed {speed} positive",
                    g.max_width
                ),
            });
        }
        g.mode = GripperMode::Move { width, speed };
        Ok(())
    }

    /// Closes the fingers at `speed` (m/s) with at most `force` (N per finger) expecting an
    /// object of `width` (m), like the Franka Hand's `grasp` (epsilons: how far the final
    /// width may be below and above `width` for the grasp to count).
    pub fn gripper_grasp(
        &mut self,
        width: f64,
        speed: f64,
        force: f64,
        epsilon_inner: f64,
        epsilon_outer: f64,
    ) -> Result<(), SimError> {
        let g = self
            .gripper
            .as_mut()
            .ok_or_else(|| SimError::Model("the robot has no gripper".into()))?;
        let ok = [width, speed, force, epsilon_inner, epsilon_outer]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
            && speed > 0.0
            && force > 0.0;
        if !ok {
            return Err(SimError::BadInput {
                what: "gripper grasp",
                reason: "width, speed, force and epsilons must be finite, speed and force positive"
                    .into(),
            });
        }
        g.mode = GripperMode::Grasp {
            width,
            speed,
            force,
            epsilon_inner,
            epsilon_outer,
        };
        Ok(())
    }

    /// The gripper's width and whether it holds something.
    pub fn gripper_status(&self) -> Option<GripperStatus> {
        let g = self.gripper.as_ref()?;
        let q = self.joint_positions()[g.dof];
        let width = q * g.width_per_unit;
        let is_grasped = match g.mode {
            GripperMode::Grasp {
                width: w,
                epsilon_inner,
                epsilon_outer,
                ..
            } => {
                width >= w - epsilon_inner
                    && width <= w + epsilon_outer
                    && (0..self.objects.len())
                        .any(|o| g.fingers.iter().all(|f| self.touches(*f, o)))
            }
            GripperMode::Move { .. } => false,
        };
        Some(GripperStatus {
            width,
            max_width: g.max_width,
            is_grasped,
        })
    }

    /// Whether any collider of `link` is in contact with object `o`.
    fn touches(&self, link: LinkId, o: usize) -> bool {
        self.object_colliders[o].iter().any(|oc| {
            self.link_colliders[link.0].iter().any(|c| {
                self.world
                    .narrow_phase
                    .contact_pair(*c, *oc)
                    .is_some_and(|p| p.has_any_active_contact())
            })
        })
    }

    /// Whether object `name` is held: it touches every finger and nothing but the robot (it is
    /// lifted with the hand).
    pub fn object_held(&self, name: &str) -> bool {
        let Some(o) = self.objects.iter().position(|(n, _)| n == name) else {
            return false;
        };
        let Some(g) = &self.gripper else {
            return false;
        };
        if !g.fingers.iter().all(|f| self.touches(*f, o)) {
            return false;
        }
        let robot: std::collections::HashSet<ColliderHandle> =
            self.link_colliders.iter().flatten().copied().collect();
        !self.object_colliders[o].iter().any(|&oc| {
            self.world.narrow_phase.contact_pairs_with(oc).any(|p| {
                let other = if p.collider1 == oc {
                    p.collider2
                } else {
                    p.collider1
                };
                p.has_any_active_contact() && !robot.contains(&other)
            })
        })
    }

    /// Whether object `name` touches the link `link` (e.g. a finger).
    pub fn object_touches_link(&self, name: &str, link: LinkId) -> bool {
        self.objects
            .iter()
            .position(|(n, _)| n == name)
            .is_some_and(|o| link.0 < self.link_colliders.len() && self.touches(link, o))
    }

    /// The feed-forward joint torques at `q`: gravity `Σ J_comᵀ m (0, 0, 9.81)` and the
    /// reference motion's inertial torque `Σ J_comᵀ m a_com + J_ωᵀ (I α + ω × I ω)` with
    /// `a_com = J_com q̈* + J̇_com q̇*`, `α = J_ω q̈* + J̇_ω q̇*`, `ω = J_ω q̇*` (i.e.
    /// `M(q) q̈* + C(q, q̇*) q̇*`; the `J̇ q̇*` terms by a forward difference along `q̇*`), as
    /// the options enable.
    fn feedforward_torques(&mut self, q: &[f64]) -> Result<(), SimError> {
        self.tau_g.fill(0.0);
        let g = if self.gravity_compensation {
            Vector3::new(0.0, 0.0, 9.81)
        } else {
            Vector3::zeros()
        };
        let accel = self.inertia_feedforward && self.target_qdd.iter().any(|a| *a != 0.0);
        let moving = self.inertia_feedforward && self.target_qd.iter().any(|v| *v != 0.0);
        const H: f64 = 1e-6;
        if moving {
            for (a, (qi, vi)) in self.q_ahead.iter_mut().zip(q.iter().zip(&self.target_qd)) {
                *a = qi + H * vi;
            }
        }
        for (li, link) in self.model.links().iter().enumerate() {
            let Some(inertial) = link.inertial else {
                continue;
            };
            if link.parent_joint.is_none() {
                continue;
            }
            let x = frame_jacobian(
                &self.model,
                &mut self.kin,
                q,
                LinkId(li),
                JacobianFrame::WorldAligned,
                &mut self.jac,
            )
            .map_err(|e| SimError::BadInput {
                what: "joint state",
                reason: e.to_string(),
            })?;
            let com = x * nalgebra::Point3::from(inertial.origin.translation.vector);
            let r = com.coords - x.translation.vector;
            let n = self.tau_g.len();
            // The COM's linear and the link's angular acceleration from q̈*.
            let (mut a_com, mut alpha) = (Vector3::zeros(), Vector3::zeros());
            if accel {
                for d in 0..n {
                    let c = self.jac.column(d);
                    let w = Vector3::new(c[3], c[4], c[5]);
                    a_com += (Vector3::new(c[0], c[1], c[2]) + w.cross(&r)) * self.target_qdd[d];
                    alpha += w * self.target_qdd[d];
                }
            }
            let rot = x.rotation * inertial.origin.rotation;
            let inertia_w = rot.matrix() * inertial.inertia * rot.matrix().transpose();
            let mut gyro = Vector3::zeros();
            if moving {
                // Velocities of the COM and the link along q̇*, here and a step H ahead.
                let xa = frame_jacobian(
                    &self.model,
                    &mut self.kin,
                    &self.q_ahead,
                    LinkId(li),
                    JacobianFrame::WorldAligned,
                    &mut self.jac_ahead,
                )
                .map_err(|e| SimError::BadInput {
                    what: "joint state",
                    reason: e.to_string(),
                })?;
                let com_a = xa * nalgebra::Point3::from(inertial.origin.translation.vector);
                let r_a = com_a.coords - xa.translation.vector;
                let (mut v0, mut w0, mut v1, mut w1) = (
                    Vector3::zeros(),
                    Vector3::zeros(),
                    Vector3::zeros(),
                    Vector3::zeros(),
                );
                for d in 0..n {
                    let qd = self.target_qd[d];
                    let c = self.jac.column(d);
                    let w = Vector3::new(c[3], c[4], c[5]);
                    v0 += (Vector3::new(c[0], c[1], c[2]) + w.cross(&r)) * qd;
                    w0 += w * qd;
                    let c = self.jac_ahead.column(d);
                    let w = Vector3::new(c[3], c[4], c[5]);
                    v1 += (Vector3::new(c[0], c[1], c[2]) + w.cross(&r_a)) * qd;
                    w1 += w * qd;
                }
                a_com += (v1 - v0) / H;
                alpha += (w1 - w0) / H;
                gyro = w0.cross(&(inertia_w * w0));
            }
            let f = (g + a_com) * inertial.mass;
            let torque = inertia_w * alpha + gyro;
            for d in 0..n {
                let c = self.jac.column(d);
                let w = Vector3::new(c[3], c[4], c[5]);
                let v = Vector3::new(c[0], c[1], c[2]) + w.cross(&r);
                self.tau_g[d] += v.dot(&f) + w.dot(&torque);
            }
        }
        Ok(())
    }

    /// Advances one fixed step. Fails (and stays failed) when the state becomes NaN or a body
    /// moves faster than 100 m/s.
    pub fn step(&mut self) -> Result<(), SimError> {
        if self.gravity_compensation {
            self.apply_targets()?;
        }
        self.apply_gripper();
        for p in &self.link_pushes {
            if let Some(rb) = self.world.bodies.get_mut(p.body) {
                rb.add_force(vec3(&p.force), true);
            }
        }
        self.world.step_with_events(&self.finger_contacts, &());
        // Pushes last the steps they were given; the bodies' accumulated forces are cleared
        // after each step (nothing else applies forces to the links).
        for p in &mut self.link_pushes {
            if let Some(rb) = self.world.bodies.get_mut(p.body) {
                rb.reset_forces(false);
            }
            p.steps_left = p.steps_left.saturating_sub(1);
        }
        self.link_pushes.retain(|p| p.steps_left > 0);
        self.time += self.dt;
        self.steps += 1;
        // Objects that fell out of the world (off the table, past any floor) leave the
        // simulation instead of falling forever.
        for (name, h) in &self.objects {
            if let Some(rb) = self
                .world
                .bodies
                .get_mut(*h)
                .filter(|rb| rb.is_enabled() && rb.position().translation.z < LOST_BELOW as f32)
            {
                rb.set_enabled(false);
                self.lost.push(name.clone());
            }
        }
        for (h, rb) in self.world.bodies.iter() {
            if !rb.is_enabled() {
                continue;
            }
            let p = rb.position();
            let v = rb.linvel();
            if !p.is_finite() || !v.is_finite() || v.length() > 100.0 {
                let name = self
                    .objects
                    .iter()
                    .find(|(_, oh)| *oh == h)
                    .map(|(n, _)| n.clone())
                    .unwrap_or_else(|| "a robot link".into());
                return Err(SimError::Diverged {
                    t: self.time,
                    what: format!("{name} at {p:?} moving at {v:?}"),
                });
            }
        }
        Ok(())
    }

    /// Renders an RGB-D frame by casting one ray per pixel through the current colliders.
    /// Rendering changes nothing in the simulation: a frame before the first step casts
    /// through every collider itself, since the broad phase is empty until then and filling
    /// it (collision detection) would take the bodies' pending changes from the first step,
    /// which then leaves every body where it is.
    pub fn render(&self, camera: &Camera) -> Frame {
        let (w, h) = (camera.width, camera.height);
        let mut rgb = vec![0u8; 3 * (w * h) as usize];
        let mut depth = vec![f32::INFINITY; (w * h) as usize];
        let r = camera.pose.rotation;
        let origin = camera.pose.translation.vector;
        let light = Vector3::new(0.4, -0.3, 1.0).normalize();
        let optical = r * Vector3::z();
        let query = self.world.query_pipeline();
        for v in 0..h {
            for u in 0..w {
                let dc = Vector3::new(
                    (u as f64 + 0.5 - camera.cx) / camera.fx,
                    (v as f64 + 0.5 - camera.cy) / camera.fy,
                    1.0,
                )
                .normalize();
                let dw = r * dc;
                let ray = Ray::new(vec3(&origin), vec3(&dw));
                let i = (v * w + u) as usize;
                let hit = if self.steps == 0 {
                    self.world
                        .colliders
                        .iter()
                        .filter(|(_, c)| c.is_enabled())
                        .filter_map(|(handle, c)| {
                            c.shape()
                                .cast_ray_and_get_normal(c.position(), &ray, 20.0, true)
                                .map(|hit| (handle, hit))
                        })
                        .min_by(|a, b| a.1.time_of_impact.total_cmp(&b.1.time_of_impact))
                } else {
                    query.cast_ray_and_get_normal(&ray, 20.0, true)
                };
                let color = match hit {
                    Some((handle, hit)) => {
                        let toi = hit.time_of_impact as f64;
                        depth[i] = (toi * dw.dot(&optical)) as f32;
                        let n = Vector3::new(
                            hit.normal.x as f64,
                            hit.normal.y as f64,
                            hit.normal.z as f64,
                        );
                        let lambert = n.dot(&light).abs();
                        let base = self.colors.get(&handle).copied().unwrap_or([0.7, 0.7, 0.7]);
                        let k = 0.35 + 0.65 * lambert;
                        [base[0] as f64 * k, base[1] as f64 * k, base[2] as f64 * k]
                    }
                    None => {
                        // Sky: lighter towards the top.
                        let t = 0.5 + 0.5 * dw.z;
                        [0.75 + 0.2 * t, 0.82 + 0.15 * t, 0.9 + 0.1 * t]
                    }
                };
                for c in 0..3 {
                    rgb[3 * i + c] = (color[c].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        }
        Frame {
            width: w,
            height: h,
            rgb,
            depth,
        }
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Objects that fell more than 2 m below the robot's base (off the table and past any
    /// floor): they are taken out of the simulation (they keep their last pose) rather than
    /// falling forever.
    pub fn lost_objects(&self) -> &[String] {
        &self.lost
    }

    /// The fixed step (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Joint positions (full configuration; mimic joints not included).
    pub fn joint_positions(&self) -> Vec<f64> {
        let mut q = Vec::with_capacity(self.dofs.len());
        self.joint_positions_into(&mut q);
        q
    }

    /// [`Sim::joint_positions`] into `out` (cleared first; its capacity is reused: no
    /// allocation at the control rate).
    pub fn joint_positions_into(&self, out: &mut Vec<f64>) {
        out.clear();
        out.extend(self.dofs.iter().map(|dj| {
            self.world
                .multibody_joints
                .get(dj.handle)
                .and_then(|(mb, link)| mb.link(link))
                .map_or(0.0, |l| l.joint.coords()[dj.coord] as f64)
        }));
    }

    /// Joint velocities.
    pub fn joint_velocities(&self) -> Vec<f64> {
        let mut qd = Vec::with_capacity(self.dofs.len());
        self.joint_velocities_into(&mut qd);
        qd
    }

    /// [`Sim::joint_velocities`] into `out` (cleared first; its capacity is reused).
    pub fn joint_velocities_into(&self, out: &mut Vec<f64>) {
        out.clear();
        out.extend(self.dofs.iter().map(|dj| {
            self.world
                .multibody_joints
                .get(dj.handle)
                .and_then(|(mb, link)| mb.link(link).map(|l| mb.joint_velocity(l)[0] as f64))
                .unwrap_or(0.0)
        }));
    }

    /// The pose of a link in the world (from the simulated bodies).
    pub fn link_pose(&self, link: LinkId) -> Option<IsometryMatrix3<f64>> {
        let (h, x_bl) = self.link_bodies.get(link.0)?;
        let p = self.world.bodies.get(*h)?.position();
        Some(from_pose(p) * x_bl)
    }

    /// The body of object `name`; a named error when there is none.
    fn object_handle(&self, name: &str) -> Result<RigidBodyHandle, SimError> {
        self.objects
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, h)| *h)
            .ok_or_else(|| SimError::BadInput {
                what: "object",
                reason: format!("no object `{name}`"),
            })
    }

    /// Gives object `name` an impulse (N·s) at its centre of mass, e.g. a push.
    pub fn push_object(&mut self, name: &str, impulse: Vector3<f64>) -> Result<(), SimError> {
        if !impulse.iter().all(|v| v.is_finite()) {
            return Err(SimError::BadInput {
                what: "impulse",
                reason: "not finite".into(),
            });
        }
        let h = self.object_handle(name)?;
        if let Some(rb) = self.world.bodies.get_mut(h) {
            rb.apply_impulse(vec3(&impulse), true);
        }
        Ok(())
    }

    /// Pushes robot link `link` with the external force `force` (N, world frame, at its body's
    /// centre of mass) for `duration_s` (rounded to whole steps, at least one): a disturbance
    /// of the arm (a bump) that its joint drives must ride out.
    pub fn push_link(
        &mut self,
        link: LinkId,
        force: Vector3<f64>,
        duration_s: f64,
    ) -> Result<(), SimError> {
        if !(force.iter().all(|v| v.is_finite()) && duration_s.is_finite() && duration_s >= 0.0) {
            return Err(SimError::BadInput {
                what: "push",
                reason: format!("force {force:?} for {duration_s} s is not finite"),
            });
        }
        let (h, _) = *self
            .link_bodies
            .get(link.0)
            .ok_or_else(|| SimError::BadInput {
                what: "link",
                reason: format!("no link {}", link.0),
            })?;
        let steps = ((duration_s / self.dt).round() as usize).max(1);
        self.link_pushes.push(LinkPush {
            body: h,
            force,
            steps_left: steps,
        });
        Ok(())
    }

    /// Puts object `name` at `pose`, at rest: a disturbance that moves it without pushing it
    /// (an episode's displaced target). Whatever it lands against is resolved by the next
    /// steps; place it free.
    pub fn place_object(
        &mut self,
        name: &str,
        pose: &IsometryMatrix3<f64>,
    ) -> Result<(), SimError> {
        let t = pose.translation.vector;
        if !(t.iter().all(|v| v.is_finite())
            && pose.rotation.matrix().iter().all(|v| v.is_finite()))
        {
            return Err(SimError::BadInput {
                what: "pose",
                reason: "not finite".into(),
            });
        }
        let h = self.object_handle(name)?;
        if let Some(rb) = self.world.bodies.get_mut(h) {
            rb.set_position(iso(pose), true);
            rb.set_linvel(vec3(&Vector3::zeros()), true);
            rb.set_angvel(vec3(&Vector3::zeros()), true);
        }
        Ok(())
    }

    /// The torque (N·m or N) each joint's motor applies at the current state: the motor law
    /// `k (q* − q) + d (q̇* − q̇)` on the feed-forward-shifted target, clamped to the effort
    /// limit (what a joint torque sensor would read, less friction).
    pub fn joint_torques(&self) -> Vec<f64> {
        let q = self.joint_positions();
        let qd = self.joint_velocities();
        (0..self.dofs.len())
            .map(|d| {
                let k = self.stiffness[d];
                let shift = if k > 0.0 { self.tau_g[d] / k } else { 0.0 };
                let tau = k * (self.target_q[d] + shift - q[d])
                    + self.damping[d] * (self.target_qd[d] - qd[d]);
                let e = self.model.dof_limits(d).effort;
                tau.clamp(-e, e)
            })
            .collect()
    }

    /// Names of the dynamic objects.
    pub fn object_names(&self) -> Vec<&str> {
        self.objects.iter().map(|(n, _)| n.as_str()).collect()
    }

    /// Pose and linear velocity of an object.
    pub fn object_state(&self, name: &str) -> Option<(IsometryMatrix3<f64>, Vector3<f64>)> {
        let (_, h) = self.objects.iter().find(|(n, _)| n == name)?;
        let rb = self.world.bodies.get(*h)?;
        let v = rb.linvel();
        Some((
            from_pose(rb.position()),
            Vector3::new(v.x as f64, v.y as f64, v.z as f64),
        ))
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }
}

fn from_pose(p: &Pose) -> IsometryMatrix3<f64> {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        p.rotation.w as f64,
        p.rotation.x as f64,
        p.rotation.y as f64,
        p.rotation.z as f64,
    ));
    IsometryMatrix3::from_parts(
        Translation3::new(
            p.translation.x as f64,
            p.translation.y as f64,
            p.translation.z as f64,
        ),
        q.to_rotation_matrix(),
    )
}

fn color_of(c: Option<[f64; 3]>, default: [f32; 3]) -> [f32; 3] {
    c.map_or(default, |c| [c[0] as f32, c[1] as f32, c[2] as f32])
}

fn check_vector(what: &'static str, v: &[f64], n: usize) -> Result<(), SimError> {
    if v.len() != n {
        return Err(SimError::BadInput {
            what,
            reason: format!("{} values, the model has {n}", v.len()),
        });
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(SimError::BadInput {
            what,
            reason: format!("value {i} is not finite"),
        });
    }
    Ok(())
}

/// The gripper: an independent prismatic joint that other joints mimic (the Panda's fingers).
fn find_gripper(model: &RobotModel, dofs: &[DofJoint], q0: &[f64]) -> Option<Gripper> {
    let (d, _) = dofs.iter().enumerate().find(|(d, dj)| {
        !dj.mimics.is_empty() && model.joint(model.dof_joints()[*d]).kind == JointKind::Prismatic
    })?;
    let jid = model.dof_joints()[d];
    let mut fingers = vec![model.joint(jid).child];
    let mut per_unit = 1.0;
    for (ji, joint) in model.joints().iter().enumerate() {
        if let Some(m) = joint.mimic
            && m.joint == jid
        {
            fingers.push(model.joint(astra_robots::JointId(ji)).child);
            per_unit += m.multiplier.abs();
        }
    }
    let upper = model.dof_limits(d).upper;
    Some(Gripper {
        dof: d,
        fingers,
        width_per_unit: per_unit,
        max_width: upper * per_unit,
        mode: GripperMode::Move {
            width: q0[d] * per_unit,
            speed: 0.1,
        },
        target: q0[d],
    })
}

/// Links parent-first.
fn topological_links(model: &RobotModel) -> Vec<LinkId> {
    let mut out = vec![model.root()];
    let mut k = 0;
    while k < out.len() {
        let l = out[k];
        for &j in &model.link(l).child_joints {
            out.push(model.joint(j).child);
        }
        k += 1;
    }
    out
}
