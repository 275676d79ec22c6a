//! The gripper: the Franka Hand's `move` and `grasp` on the coupled fingers, its status, and
//! the stiffer contacts of the fingers.

use astra_robots::{JointKind, LinkId, RobotModel};
use rapier3d::prelude::*;

use crate::arm::{Arm, DofJoint};
use crate::{Sim, SimError};

/// The contact hook of [`SimOptions::finger_contact_stiffness`](crate::SimOptions): penetrating
/// solver contacts of finger colliders (the only colliders with the hook active) have their
/// depth scaled. Rapier bakes a changed depth into the contact's anchors, so the solver pushes
/// as if the bodies overlapped that much.
pub(crate) struct FingerContacts {
    pub(crate) stiffness: f32,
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

/// The gripper: the configuration index of its (coupled) fingers and their links.
#[derive(Debug, Clone)]
pub(crate) struct Gripper {
    pub(crate) dof: usize,
    /// Finger links: the one driven by `dof` and its mimics.
    pub(crate) fingers: Vec<LinkId>,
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

impl Gripper {
    /// The gripper: an independent prismatic joint that other joints mimic (the Panda's
    /// fingers), holding its start width `q0`.
    pub(crate) fn find(model: &RobotModel, dofs: &[DofJoint], q0: &[f64]) -> Option<Self> {
        let (d, _) = dofs.iter().enumerate().find(|(d, dj)| {
            !dj.mimics.is_empty()
                && model.joint(model.dof_joints()[*d]).kind == JointKind::Prismatic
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
        Some(Self {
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

    /// Drives the fingers for the current mode (every step).
    pub(crate) fn drive(
        &mut self,
        arm: &Arm,
        world: &mut PhysicsWorld,
        model: &RobotModel,
        dt: f64,
    ) {
        let d = self.dof;
        let dj = &arm.dofs[d];
        let (k, damp) = (arm.stiffness[d], arm.damping[d]);
        let Some((mb, link)) = world.multibody_joints.get_mut(dj.handle) else {
            return;
        };
        let Some(l) = mb.link_mut(link) else {
            return;
        };
        let q = l.joint.coords()[dj.coord] as f64;
        let effort = model.dof_limits(d).effort;
        match self.mode {
            GripperMode::Move { width, speed } => {
                // A position target that moves at `speed` towards the commanded width.
                let goal =
                    (width / self.width_per_unit).clamp(0.0, self.max_width / self.width_per_unit);
                let step = speed / self.width_per_unit * dt;
                self.target += (goal - self.target).clamp(-step, step);
                let v = if (goal - self.target).abs() > 0.0 {
                    (goal - self.target).signum() * speed / self.width_per_unit
                } else {
                    0.0
                };
                l.joint.data.set_motor(
                    dj.axis,
                    self.target as f32,
                    v as f32,
                    k as f32,
                    damp as f32,
                );
                l.joint.data.set_motor_max_force(dj.axis, effort as f32);
            }
            GripperMode::Grasp { speed, force, .. } => {
                // Close at `speed` pushing with at most `force` per finger.
                let v = -speed / self.width_per_unit;
                l.joint
                    .data
                    .set_motor(dj.axis, q as f32, v as f32, 0.0, (10.0 * effort) as f32);
                l.joint
                    .data
                    .set_motor_max_force(dj.axis, force.min(effort) as f32);
            }
        }
    }
}

impl Sim {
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
        let width = self.arm.joint_position(&self.world, g.dof) * g.width_per_unit;
        let is_grasped = match g.mode {
            GripperMode::Grasp {
                width: w,
                epsilon_inner,
                epsilon_outer,
                ..
            } => {
                width >= w - epsilon_inner
                    && width <= w + epsilon_outer
                    && (0..self.objects.bodies.len())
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
}
