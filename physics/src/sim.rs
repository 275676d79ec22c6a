//! [`Sim`]: the world and its parts, and the fixed step.

use std::collections::HashMap;

use astra_robots::RobotModel;
use rapier3d::prelude::*;

use crate::SimError;
use crate::arm::Arm;
use crate::disturb::{self, LinkPush};
use crate::gripper::{FingerContacts, Gripper};
use crate::objects::Objects;

/// A simulated robot in a scene.
///
/// Built by [`Sim::new`] (module `build`); commanded and sensed through the arm's, the
/// gripper's and the objects' methods (modules `arm`, `gripper`, `objects`, `disturb`);
/// rendered by [`Sim::render`] (module `camera`).
pub struct Sim {
    pub(crate) world: PhysicsWorld,
    pub(crate) model: RobotModel,
    pub(crate) arm: Arm,
    pub(crate) gripper: Option<Gripper>,
    pub(crate) objects: Objects,
    /// External forces on robot links still being applied ([`Sim::push_link`]).
    pub(crate) link_pushes: Vec<LinkPush>,
    pub(crate) finger_contacts: FingerContacts,
    /// Colour of every collider, for cameras.
    pub(crate) colors: HashMap<ColliderHandle, [f32; 3]>,
    pub(crate) time: f64,
    pub(crate) steps: u64,
    pub(crate) dt: f64,
}

impl std::fmt::Debug for Sim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sim")
            .field("time", &self.time)
            .field("steps", &self.steps)
            .field("objects", &self.objects.bodies.len())
            .finish()
    }
}

impl Sim {
    /// Advances one fixed step. Fails (and stays failed) when the state becomes NaN or a body
    /// moves faster than 100 m/s.
    pub fn step(&mut self) -> Result<(), SimError> {
        if self.arm.gravity_compensation {
            self.apply_targets()?;
        }
        if let Some(g) = self.gripper.as_mut() {
            g.drive(&self.arm, &mut self.world, &self.model, self.dt);
        }
        self.objects.resist_rolling(&mut self.world);
        disturb::apply_pushes(&self.link_pushes, &mut self.world);
        self.world.step_with_events(&self.finger_contacts, &());
        disturb::end_step(&mut self.link_pushes, &mut self.world);
        self.time += self.dt;
        self.steps += 1;
        self.objects.retire_lost(&mut self.world);
        for (h, rb) in self.world.bodies.iter() {
            if !rb.is_enabled() {
                continue;
            }
            let p = rb.position();
            let v = rb.linvel();
            if !p.is_finite() || !v.is_finite() || v.length() > 100.0 {
                let name = self.objects.name_of(h).unwrap_or("a robot link");
                return Err(SimError::Diverged {
                    t: self.time,
                    what: format!("{name} at {p:?} moving at {v:?}"),
                });
            }
        }
        Ok(())
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The rolling resistance it was built with ([`crate::SimOptions::rolling_resistance`], m).
    pub fn rolling_resistance(&self) -> f64 {
        self.objects.rolling_resistance
    }

    /// The fixed step (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }
}
