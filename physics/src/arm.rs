//! The arm: the multibody's joints, their PD motors with the gravity and inertia
//! feed-forward, and joint sensing.
//!
//! Every movable joint has a force-based motor: `τ = k (q* − q) + d (q̇* − q̇)`, clamped to the
//! joint's effort limit. With the feed-forward the commanded position is shifted by `τ_ff/k`,
//! so the motor adds exactly `τ_ff` while it is not saturated (the crate's overview).

use std::collections::HashSet;

use astra_robots::{DynamicsData, GRAVITY, LinkId, RobotModel, inverse_dynamics};
use nalgebra::{IsometryMatrix3, Vector3};
use rapier3d::prelude::*;

use crate::convert::from_pose;
use crate::error::check_vector;
use crate::{Sim, SimError};

/// One configuration index's joint in the multibody.
#[derive(Debug, Clone)]
pub(crate) struct DofJoint {
    pub(crate) handle: MultibodyJointHandle,
    pub(crate) axis: JointAxis,
    /// Index of the joint's coordinate in rapier's spatial coordinates.
    pub(crate) coord: usize,
    /// Mimic joints driven by this index.
    pub(crate) mimics: Vec<Mimic>,
}

/// A joint that mimics a configuration index: `q = multiplier · q[dof] + offset`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Mimic {
    pub(crate) handle: MultibodyJointHandle,
    pub(crate) axis: JointAxis,
    /// Index of the joint's coordinate in rapier's spatial coordinates.
    pub(crate) coord: usize,
    pub(crate) multiplier: f64,
    pub(crate) offset: f64,
}

/// The arm's part of a [`Sim`]: its joints and link bodies, the motors' gains and targets,
/// and the feed-forward.
pub(crate) struct Arm {
    pub(crate) dofs: Vec<DofJoint>,
    /// Rigid body of each link (links joined by fixed joints share one) and `X_BL`.
    pub(crate) link_bodies: Vec<(RigidBodyHandle, IsometryMatrix3<f64>)>,
    /// Colliders of each link (indexed by link).
    pub(crate) link_colliders: Vec<Vec<ColliderHandle>>,
    /// Every collider of the robot.
    pub(crate) colliders: HashSet<ColliderHandle>,
    pub(crate) stiffness: Vec<f64>,
    pub(crate) damping: Vec<f64>,
    pub(crate) gravity_compensation: bool,
    pub(crate) inertia_feedforward: bool,
    target_q: Vec<f64>,
    target_qd: Vec<f64>,
    target_qdd: Vec<f64>,
    feedforward: Feedforward,
}

/// The feed-forward torques and the scratch they are computed in (nothing is allocated per
/// step).
struct Feedforward {
    dynamics: DynamicsData,
    /// The joint positions the torques are computed at.
    q: Vec<f64>,
    /// Zero velocities and accelerations (the reference motion without the inertial part).
    zeros: Vec<f64>,
    /// The torques.
    tau: Vec<f64>,
}

/// The position of `dj`'s joint in `world` (0 where the multibody has none).
fn position_of(dj: &DofJoint, world: &PhysicsWorld) -> f64 {
    world
        .multibody_joints
        .get(dj.handle)
        .and_then(|(mb, link)| mb.link(link))
        .map_or(0.0, |l| l.joint.coords()[dj.coord] as f64)
}

/// The joint positions of `dofs` in `world` into `out` (cleared first).
fn read_positions(dofs: &[DofJoint], world: &PhysicsWorld, out: &mut Vec<f64>) {
    out.clear();
    out.extend(dofs.iter().map(|dj| position_of(dj, world)));
}

impl Arm {
    /// The arm at rest with targets `q0`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        model: &RobotModel,
        dofs: Vec<DofJoint>,
        link_bodies: Vec<(RigidBodyHandle, IsometryMatrix3<f64>)>,
        link_colliders: Vec<Vec<ColliderHandle>>,
        (stiffness, damping): (Vec<f64>, Vec<f64>),
        gravity_compensation: bool,
        inertia_feedforward: bool,
        q0: &[f64],
    ) -> Self {
        let nq = model.nq();
        Self {
            colliders: link_colliders.iter().flatten().copied().collect(),
            dofs,
            link_bodies,
            link_colliders,
            stiffness,
            damping,
            gravity_compensation,
            inertia_feedforward,
            target_q: q0.to_vec(),
            target_qd: vec![0.0; nq],
            target_qdd: vec![0.0; nq],
            feedforward: Feedforward {
                dynamics: DynamicsData::new(model),
                q: Vec::with_capacity(nq),
                zeros: vec![0.0; nq],
                tau: vec![0.0; nq],
            },
        }
    }

    /// The position of configuration index `d` (0 where the multibody has none).
    pub(crate) fn joint_position(&self, world: &PhysicsWorld, d: usize) -> f64 {
        position_of(&self.dofs[d], world)
    }

    /// Puts the multibody at `q` (at rest), e.g. for the start.
    pub(crate) fn set_positions(
        &self,
        world: &mut PhysicsWorld,
        q: &[f64],
    ) -> Result<(), SimError> {
        let Some(first) = self.dofs.first() else {
            return Ok(());
        };
        let Some((mb, _)) = world.multibody_joints.get_mut(first.handle) else {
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
            let Some((mb2, link)) = world.multibody_joints.get(h) else {
                continue;
            };
            let id = mb2.link(link).map(|l| l.assembly_id()).unwrap_or(0);
            if id < disp.len() {
                disp[id] = value as f32;
            }
        }
        let Some((mb, _)) = world.multibody_joints.get_mut(first.handle) else {
            return Err(SimError::Model("the arm has no multibody".into()));
        };
        mb.apply_displacements(&disp);
        mb.forward_kinematics(&world.bodies, false);
        mb.update_rigid_bodies(&mut world.bodies, false);
        Ok(())
    }

    /// Takes new targets (checked: one finite value per configuration index).
    fn set_targets(&mut self, q: &[f64], qd: &[f64], qdd: Option<&[f64]>) -> Result<(), SimError> {
        let nq = self.target_q.len();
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
        Ok(())
    }

    /// Writes the motor targets (with the feed-forward torque folded in) of every
    /// configuration index but `skip` (the gripper's, which drives itself).
    pub(crate) fn apply_targets(
        &mut self,
        world: &mut PhysicsWorld,
        model: &RobotModel,
        skip: Option<usize>,
    ) -> Result<(), SimError> {
        if self.gravity_compensation || self.inertia_feedforward {
            read_positions(&self.dofs, world, &mut self.feedforward.q);
            self.feedforward.compute(
                model,
                self.gravity_compensation,
                self.inertia_feedforward,
                &self.target_qd,
                &self.target_qdd,
            )?;
        } else {
            self.feedforward.tau.fill(0.0);
        }
        for d in 0..self.dofs.len() {
            if Some(d) == skip {
                continue;
            }
            let k = self.stiffness[d];
            let shift = if k > 0.0 {
                self.feedforward.tau[d] / k
            } else {
                0.0
            };
            let target = self.target_q[d] + shift;
            let (h, axis) = (self.dofs[d].handle, self.dofs[d].axis);
            if let Some((mb, link)) = world.multibody_joints.get_mut(h)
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
                if let Some((mb, link)) = world.multibody_joints.get_mut(h)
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
}

impl Feedforward {
    /// The feed-forward joint torques at `self.q`: `τ = M(q) q̈* + C(q, q̇*) q̇* + g(q)`
    /// ([`astra_robots::inverse_dynamics`] at the measured positions and the reference
    /// motion's velocity and acceleration), the gravity term as `gravity`, the others as
    /// `inertia` enable.
    fn compute(
        &mut self,
        model: &RobotModel,
        gravity: bool,
        inertia: bool,
        target_qd: &[f64],
        target_qdd: &[f64],
    ) -> Result<(), SimError> {
        let g = if gravity { GRAVITY } else { Vector3::zeros() };
        let (qd, qdd) = if inertia {
            (target_qd, target_qdd)
        } else {
            (&self.zeros[..], &self.zeros[..])
        };
        inverse_dynamics(
            model,
            &mut self.dynamics,
            &self.q,
            qd,
            qdd,
            &g,
            &mut self.tau,
        )
        .map_err(|e| SimError::BadInput {
            what: "joint state",
            reason: e.to_string(),
        })
    }
}

impl Sim {
    /// Writes the motor targets of the arm (the gripper drives its own).
    pub(crate) fn apply_targets(&mut self) -> Result<(), SimError> {
        let gripper_dof = self.gripper.as_ref().map(|g| g.dof);
        self.arm
            .apply_targets(&mut self.world, &self.model, gripper_dof)
    }

    /// Commands joint position and velocity targets (full configuration; mimic joints follow
    /// their source).
    pub fn command(&mut self, q: &[f64], qd: &[f64]) -> Result<(), SimError> {
        self.arm.set_targets(q, qd, None)?;
        self.apply_targets()
    }

    /// Commands positions, velocities and the accelerations of the reference motion (used by
    /// the inertial feed-forward).
    pub fn command_with_acceleration(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
    ) -> Result<(), SimError> {
        self.arm.set_targets(q, qd, Some(qdd))?;
        self.apply_targets()
    }

    /// Joint positions (full configuration; mimic joints not included).
    pub fn joint_positions(&self) -> Vec<f64> {
        let mut q = Vec::with_capacity(self.arm.dofs.len());
        self.joint_positions_into(&mut q);
        q
    }

    /// [`Sim::joint_positions`] into `out` (cleared first; its capacity is reused: no
    /// allocation at the control rate).
    pub fn joint_positions_into(&self, out: &mut Vec<f64>) {
        read_positions(&self.arm.dofs, &self.world, out);
    }

    /// Joint velocities.
    pub fn joint_velocities(&self) -> Vec<f64> {
        let mut qd = Vec::with_capacity(self.arm.dofs.len());
        self.joint_velocities_into(&mut qd);
        qd
    }

    /// [`Sim::joint_velocities`] into `out` (cleared first; its capacity is reused).
    pub fn joint_velocities_into(&self, out: &mut Vec<f64>) {
        out.clear();
        out.extend(self.arm.dofs.iter().map(|dj| {
            self.world
                .multibody_joints
                .get(dj.handle)
                .and_then(|(mb, link)| mb.link(link).map(|l| mb.joint_velocity(l)[0] as f64))
                .unwrap_or(0.0)
        }));
    }

    /// The torque (N·m or N) each joint's motor applies at the current state: the motor law
    /// `k (q* − q) + d (q̇* − q̇)` on the feed-forward-shifted target, clamped to the effort
    /// limit (what a joint torque sensor would read, less friction).
    pub fn joint_torques(&self) -> Vec<f64> {
        let q = self.joint_positions();
        let qd = self.joint_velocities();
        let a = &self.arm;
        (0..a.dofs.len())
            .map(|d| {
                let k = a.stiffness[d];
                let shift = if k > 0.0 {
                    a.feedforward.tau[d] / k
                } else {
                    0.0
                };
                let tau =
                    k * (a.target_q[d] + shift - q[d]) + a.damping[d] * (a.target_qd[d] - qd[d]);
                let e = self.model.dof_limits(d).effort;
                tau.clamp(-e, e)
            })
            .collect()
    }

    /// The pose of a link in the world (from the simulated bodies).
    pub fn link_pose(&self, link: LinkId) -> Option<IsometryMatrix3<f64>> {
        let (h, x_bl) = self.arm.link_bodies.get(link.0)?;
        let p = self.world.bodies.get(*h)?.position();
        Some(from_pose(p) * x_bl)
    }
}
