//! The world built from a robot model and a scene: the arm as a reduced-coordinate multibody
//! on a fixed base (one rigid body per group of links that fixed joints join, with the URDF
//! inertials and collision shapes), then the scene's obstacles and objects.

use std::collections::HashMap;

use astra_control::{Scene, SceneBody};
use astra_robots::{Geometry, JointKind, KinematicsData, LinkId, RobotModel, forward_kinematics};
use nalgebra::{IsometryMatrix3, Matrix3, Rotation3, Translation3, Vector3};
use rapier3d::prelude::*;

use crate::arm::{Arm, DofJoint, Mimic};
use crate::convert::{iso, vec3};
use crate::disturb::LinkPush;
use crate::error::check_vector;
use crate::gripper::{FingerContacts, Gripper};
use crate::objects::Objects;
use crate::{Sim, SimError, SimOptions};

/// The collision group of the robot's colliders.
const ROBOT_GROUP: Group = Group::GROUP_1;

/// Rigid body of each link (links joined by fixed joints share one) and `X_BL`.
type LinkBodies = Vec<(RigidBodyHandle, IsometryMatrix3<f64>)>;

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
        options.validate()?;
        check_vector("start configuration", q0, model.nq())?;
        let gains = options.gains(model)?;
        let mut world = new_world(options);
        let mut kin = KinematicsData::new(model);
        forward_kinematics(model, &mut kin, q0).map_err(|e| SimError::BadInput {
            what: "start configuration",
            reason: e.to_string(),
        })?;
        let order = topological_links(model);
        let link_bodies = insert_link_bodies(model, &kin, &order, &mut world)?;
        let link_colliders = insert_link_colliders(model, &link_bodies, options, &mut world);
        let dofs = insert_joints(model, &order, &link_bodies, &mut world)?;
        let gripper = Gripper::find(model, &dofs, q0);
        let arm = Arm::new(
            model,
            dofs,
            link_bodies,
            link_colliders,
            gains,
            options.gravity_compensation,
            options.inertia_feedforward,
            q0,
        );
        let mut sim = Self {
            world,
            model: model.clone(),
            arm,
            gripper,
            objects: Objects {
                rolling_resistance: options.rolling_resistance,
                ..Objects::default()
            },
            link_pushes: Vec::<LinkPush>::new(),
            finger_contacts: FingerContacts {
                stiffness: options.finger_contact_stiffness as f32,
            },
            colors: HashMap::new(),
            time: 0.0,
            steps: 0,
            dt: options.dt,
        };
        sim.color_robot();
        if options.finger_contact_stiffness > 1.0 {
            sim.stiffen_finger_contacts();
        }
        sim.couple_fingers();
        sim.arm.set_positions(&mut sim.world, q0)?;
        sim.insert_scene(scene, options);
        sim.apply_targets()?;
        Ok(sim)
    }

    /// Panda colours: white arm, dark hand and fingers.
    fn color_robot(&mut self) {
        for (li, cs) in self.arm.link_colliders.iter().enumerate() {
            let name = &self.model.link(LinkId(li)).name;
            let c = if name.contains("hand") || name.contains("finger") {
                [0.25, 0.25, 0.27]
            } else {
                [0.92, 0.92, 0.92]
            };
            for h in cs {
                self.colors.insert(*h, c);
            }
        }
    }

    /// Turns on the finger colliders' contact hook ([`FingerContacts`]).
    fn stiffen_finger_contacts(&mut self) {
        let Some(g) = &self.gripper else {
            return;
        };
        for f in &g.fingers {
            for h in &self.arm.link_colliders[f.0] {
                if let Some(c) = self.world.colliders.get_mut(*h) {
                    c.set_active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS);
                }
            }
        }
    }

    /// Couples the mimic fingers to their source exactly (rapier3d-urdf would ignore
    /// `<mimic>`).
    fn couple_fingers(&mut self) {
        let Some(g) = &self.gripper else {
            return;
        };
        let src = self.arm.dofs[g.dof].clone();
        for &Mimic {
            handle: h,
            coord,
            multiplier: mult,
            offset: off,
            ..
        } in &src.mimics
        {
            let l1 = self.world.multibody_joints.get(src.handle).map(|(_, l)| l);
            let l2 = self.world.multibody_joints.get(h).map(|(_, l)| l);
            if let (Some(l1), Some(l2), Some((mb, _))) =
                (l1, l2, self.world.multibody_joints.get_mut(h))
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

    /// The scene's fixed obstacles, then its dynamic objects (with CCD).
    fn insert_scene(&mut self, scene: &Scene, options: &SimOptions) {
        for b in &scene.obstacles {
            let h = self
                .world
                .insert_body(RigidBodyBuilder::fixed().pose(iso(&b.pose)));
            for (at, shape, _) in collider_parts(b) {
                let ch = self.world.insert_collider(
                    ColliderBuilder::new(shape)
                        .position(at)
                        .friction(b.friction as f32)
                        .restitution(b.restitution as f32),
                    Some(h),
                );
                self.colors.insert(ch, color_of(b.color, [0.6, 0.6, 0.6]));
            }
        }
        for b in &scene.objects {
            let h = self.world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(iso(&b.pose))
                    .ccd_enabled(true)
                    .can_sleep(options.objects_can_sleep),
            );
            let mass = b.mass.unwrap_or(0.1);
            let mut handles = Vec::new();
            for (at, shape, share) in collider_parts(b) {
                let ch = self.world.insert_collider(
                    ColliderBuilder::new(shape)
                        .position(at)
                        .mass((mass * share) as f32)
                        .friction(b.friction as f32)
                        .restitution(b.restitution as f32),
                    Some(h),
                );
                self.colors.insert(ch, color_of(b.color, [0.8, 0.3, 0.3]));
                handles.push(ch);
            }
            self.objects.bodies.push((b.name.clone(), h));
            self.objects.colliders.push(handles);
        }
    }
}

/// An empty world with the options' step and solver settings, Z up.
fn new_world(options: &SimOptions) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = options.dt as f32;
    world.integration_parameters.num_solver_iterations = options.solver_iterations;
    world.integration_parameters.num_internal_pgs_iterations = options.pgs_iterations;
    world.integration_parameters.friction_in_bias_pass = options.friction_in_bias_pass;
    world.integration_parameters.normalized_prediction_distance =
        options.prediction_distance as f32 / world.integration_parameters.length_unit;
    world
}

/// One rigid body per link that a movable joint moves (or the root), fixed children merged
/// into their parent's with their inertials; `order` is parent-first.
fn insert_link_bodies(
    model: &RobotModel,
    kin: &KinematicsData,
    order: &[LinkId],
    world: &mut PhysicsWorld,
) -> Result<LinkBodies, SimError> {
    let n_links = model.links().len();
    let mut owner: Vec<Option<(LinkId, IsometryMatrix3<f64>)>> = vec![None; n_links];
    for &l in order {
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
    for &l in order {
        let (b, _) = owner[l.0].expect("assigned above");
        if b != l {
            continue;
        }
        let mut mass = MassProperties::default();
        let mut any = false;
        for &m in order {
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
                mass += MassProperties::with_inertia_matrix(vec3(&c), inertial.mass as f32, mat);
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
    Ok(link_bodies)
}

/// `shape` less the safety `margin` ([`SimOptions::robot_without_margin`]): a capsule or a
/// ball with its radius less `margin` (kept at least 1 mm), a rounded hull
/// (`astra_robots::Geometry::RoundedMesh`) with its border less `margin` (the hull itself
/// when nothing is left), anything else as it is.
pub(crate) fn without_margin(shape: &SharedShape, margin: f64) -> SharedShape {
    let shrunk = |r: f32| (r - margin as f32).max(0.001);
    if let Some(c) = shape.as_capsule() {
        SharedShape::capsule(c.segment.a, c.segment.b, shrunk(c.radius))
    } else if let Some(b) = shape.as_ball() {
        SharedShape::ball(shrunk(b.radius))
    } else if let Some(r) = shape.as_round_convex_polyhedron() {
        let border = f64::from(r.border_radius) - margin;
        astra_robots::geometry::rounded_hull_with_border(shape, border)
            .unwrap_or_else(|| shape.clone())
    } else {
        shape.clone()
    }
}

/// The model's collision shapes on their links' bodies; the colliders of each link.
fn insert_link_colliders(
    model: &RobotModel,
    link_bodies: &LinkBodies,
    options: &SimOptions,
    world: &mut PhysicsWorld,
) -> Vec<Vec<ColliderHandle>> {
    let mut link_colliders = vec![Vec::new(); model.links().len()];
    for c in model.collision_shapes() {
        let (h, x_bl) = link_bodies[c.link.0];
        // The robot's links never push each other (their coarse capsules overlap at the
        // joints and between link1 and link3); they touch everything else.
        let groups = InteractionGroups::new(
            ROBOT_GROUP,
            Group::ALL.difference(ROBOT_GROUP),
            InteractionTestMode::And,
        );
        let shape = if options.robot_without_margin {
            without_margin(&c.shape, model.safety_margin())
        } else {
            c.shape.clone()
        };
        let collider = ColliderBuilder::new(shape)
            .position(iso(&(x_bl * c.origin)))
            .density(0.0)
            .friction(options.robot_friction as f32)
            .collision_groups(groups);
        let ch = world.insert_collider(collider, Some(h));
        link_colliders[c.link.0].push(ch);
    }
    link_colliders
}

/// The movable joints as multibody joints with force-based motors and the model's limits;
/// the joint of each configuration index with the joints that mimic it.
fn insert_joints(
    model: &RobotModel,
    order: &[LinkId],
    link_bodies: &LinkBodies,
    world: &mut PhysicsWorld,
) -> Result<Vec<DofJoint>, SimError> {
    let mut by_joint: Vec<Option<(MultibodyJointHandle, JointAxis, usize)>> =
        vec![None; model.joints().len()];
    for &l in order {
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
    let mut dofs = Vec::with_capacity(model.nq());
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
    Ok(dofs)
}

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

/// The rotation taking the x axis onto `a`.
fn x_onto(a: &Vector3<f64>) -> Rotation3<f64> {
    Rotation3::rotation_between(&Vector3::x(), a).unwrap_or_else(|| {
        // a = −x: half a turn about z.
        Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    })
}

fn color_of(c: Option<[f64; 3]>, default: [f32; 3]) -> [f32; 3] {
    c.map_or(default, |c| [c[0] as f32, c[1] as f32, c[2] as f32])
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Capsules and balls lose the margin from their radius (the segment unchanged, at least
    /// 1 mm left); boxes stay as they are.
    #[test]
    fn without_margin_shrinks_the_rounded_shapes_only() {
        let a = Vector::new(0.0, -0.06, 0.0);
        let b = Vector::new(0.0, 0.06, 0.0);
        let c = without_margin(&SharedShape::capsule(a, b, 0.05), 0.01);
        let c = c.as_capsule().expect("a capsule");
        assert!((c.radius - 0.04).abs() < 1e-7, "{}", c.radius);
        assert_eq!((c.segment.a, c.segment.b), (a, b));
        let s = without_margin(&SharedShape::ball(0.03), 0.01);
        assert!((s.as_ball().expect("a ball").radius - 0.02).abs() < 1e-7);
        let tiny = without_margin(&SharedShape::ball(0.005), 0.01);
        assert!((tiny.as_ball().expect("a ball").radius - 0.001).abs() < 1e-7);
        let bx = without_margin(&SharedShape::cuboid(0.01, 0.02, 0.03), 0.01);
        // A rounded hull loses its border: the hull itself.
        let pts = [
            rapier3d::parry::math::Vector::new(0.0, 0.0, 0.0),
            rapier3d::parry::math::Vector::new(0.1, 0.0, 0.0),
            rapier3d::parry::math::Vector::new(0.0, 0.1, 0.0),
            rapier3d::parry::math::Vector::new(0.0, 0.0, 0.1),
        ];
        let round = SharedShape::round_convex_hull(&pts, 0.01).unwrap();
        let hull = without_margin(&round, 0.01);
        assert!(hull.as_round_convex_polyhedron().is_none());
        assert_eq!(hull.as_convex_polyhedron().unwrap().points().len(), 4);
        let thinner = without_margin(&round, 0.004);
        assert!((thinner.as_round_convex_polyhedron().unwrap().border_radius - 0.006).abs() < 1e-6);
        let h = bx.as_cuboid().expect("a box").half_extents;
        assert_eq!((h.x, h.y, h.z), (0.01, 0.02, 0.03));
    }
}
