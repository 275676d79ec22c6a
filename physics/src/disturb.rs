//! Disturbances: an object pushed or moved, a robot link pushed for a while.

use astra_robots::LinkId;
use nalgebra::{IsometryMatrix3, Vector3};
use rapier3d::prelude::*;

use crate::convert::{iso, vec3};
use crate::{Sim, SimError};

/// An external force on a robot link for some steps ([`Sim::push_link`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct LinkPush {
    /// The link's body.
    body: RigidBodyHandle,
    /// The force (N, world frame, at the body's centre of mass).
    force: Vector3<f64>,
    /// Steps it still lasts.
    steps_left: usize,
}

/// Adds the pushes' forces to their bodies before a step.
pub(crate) fn apply_pushes(pushes: &[LinkPush], world: &mut PhysicsWorld) {
    for p in pushes {
        if let Some(rb) = world.bodies.get_mut(p.body) {
            rb.add_force(vec3(&p.force), true);
        }
    }
}

/// After a step: pushes last the steps they were given; the bodies' accumulated forces are
/// cleared (nothing else applies forces to the links).
pub(crate) fn end_step(pushes: &mut Vec<LinkPush>, world: &mut PhysicsWorld) {
    for p in pushes.iter_mut() {
        if let Some(rb) = world.bodies.get_mut(p.body) {
            rb.reset_forces(false);
        }
        p.steps_left = p.steps_left.saturating_sub(1);
    }
    pushes.retain(|p| p.steps_left > 0);
}

impl Sim {
    /// Gives object `name` an impulse (N·s) at its centre of mass, e.g. a push.
    pub fn push_object(&mut self, name: &str, impulse: Vector3<f64>) -> Result<(), SimError> {
        if !impulse.iter().all(|v| v.is_finite()) {
            return Err(SimError::BadInput {
                what: "impulse",
                reason: "not finite".into(),
            });
        }
        let h = self.objects.handle(name)?;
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
            .arm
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
        let h = self.objects.handle(name)?;
        if let Some(rb) = self.world.bodies.get_mut(h) {
            rb.set_position(iso(pose), true);
            rb.set_linvel(vec3(&Vector3::zeros()), true);
            rb.set_angvel(vec3(&Vector3::zeros()), true);
        }
        Ok(())
    }
}
