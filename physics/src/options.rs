//! The simulation's options and the default joint gains.

use astra_robots::{JointKind, RobotModel};

use crate::SimError;

/// Options of a [`Sim`](crate::Sim).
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
    /// Add the inertial torque of the reference motion, `M(q) q̈* + C(q, q̇*) q̇*` (the
    /// commanded velocities' terms whenever they are not zero, the accelerations' when
    /// commands carry them).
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
    /// Rolling resistance of the objects on fixed bodies (the table, fixed obstacles): the
    /// lever arm `b` (m) of the torque `b · N` (N the contact's normal force) that opposes an
    /// object's rolling, the part of its angular velocity about axes in the contact plane.
    /// Rapier's point contacts have none, so a ball, an apple or a can on its side that a
    /// finger nudged rolled on at a few cm/s until it left the table. With `b`, a solid ball
    /// of radius `r` rolling on the table slows at `(5/7) g b / r` (0.2 m/s² for `b` = 1 mm,
    /// `r` = 3.5 cm; `tests/sim.rs` checks the stopping distance); 0 turns it off. Spinning
    /// about the normal is rapier's own twist friction.
    pub rolling_resistance: f64,
    /// Simulate the robot without the planning margin: every capsule and ball of the model's
    /// collision shapes shrunk by the model's [`RobotModel::safety_margin`], the margin the
    /// planner keeps, which a robot description carries on its rounded shapes (the Panda's
    /// URDF capsules are franka_ros's radii plus the sidecar's 1 cm; a box cannot be grown by
    /// a margin without rounding it, so boxes, like the Panda's finger boxes, cylinders and
    /// meshes stay as they are).
    /// Off, the robot pushes objects with its planning shapes: the Panda's hand capsule then
    /// reaches 9 mm below the lowest point of the real hand (its collision mesh,
    /// `robots/franka_panda/collision/hand.stl`, 3.74 cm above the TCP; without the margin
    /// the capsule's lowest point is 3.84 cm above the TCP, 1 mm above the mesh's), and a
    /// grasp more than 2.8 cm below the top of a tall object pressed the hand onto it. The
    /// capsules are still coarse: Franka's meshes stick out of them by up to 17.7 mm at the
    /// hand's lower corners and 61.5 mm at link 5's forearm housing (BENCHMARKS.md "The
    /// collision capsules against Franka's meshes").
    pub robot_without_margin: bool,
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
            rolling_resistance: 0.001,
            robot_without_margin: true,
        }
    }
}

impl SimOptions {
    /// Checks the options that do not depend on the model: the step, the iteration counts and
    /// the finger contacts' stiffness.
    pub(crate) fn validate(&self) -> Result<(), SimError> {
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 0.01) {
            return Err(SimError::Options(format!(
                "dt must be in (0, 0.01] s, got {}",
                self.dt
            )));
        }
        if self.solver_iterations == 0 || self.pgs_iterations == 0 {
            return Err(SimError::Options(
                "solver_iterations and pgs_iterations must be ≥ 1".into(),
            ));
        }
        if !(self.finger_contact_stiffness.is_finite() && self.finger_contact_stiffness >= 1.0) {
            return Err(SimError::Options(format!(
                "finger_contact_stiffness must be ≥ 1, got {}",
                self.finger_contact_stiffness
            )));
        }
        if !(self.rolling_resistance.is_finite() && self.rolling_resistance >= 0.0) {
            return Err(SimError::Options(format!(
                "rolling_resistance must be a finite length ≥ 0 (m), got {}",
                self.rolling_resistance
            )));
        }
        Ok(())
    }

    /// The motors' stiffness and damping for `model`: the options' or [`default_gains`],
    /// checked (one finite, non-negative value per configuration index).
    pub(crate) fn gains(&self, model: &RobotModel) -> Result<(Vec<f64>, Vec<f64>), SimError> {
        let nq = model.nq();
        let (k_default, d_default) = default_gains(model);
        let stiffness = self.stiffness.clone().unwrap_or(k_default);
        let damping = self.damping.clone().unwrap_or(d_default);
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
        Ok((stiffness, damping))
    }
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
