//! The dynamic objects: their bodies, contacts with the hand, poses, and the ones that fell
//! out of the world.

use astra_robots::LinkId;
use nalgebra::{IsometryMatrix3, Vector3};
use rapier3d::prelude::*;

use crate::convert::from_pose;
use crate::{Sim, SimError};

/// Height (m, base frame) below which an object counts as fallen out of the world.
const LOST_BELOW: f64 = -2.0;

/// The objects' part of a [`Sim`].
#[derive(Debug, Default)]
pub(crate) struct Objects {
    /// Each object's name and body, in the scene's order.
    pub(crate) bodies: Vec<(String, RigidBodyHandle)>,
    /// Each object's colliders (one per convex part of a compound).
    pub(crate) colliders: Vec<Vec<ColliderHandle>>,
    /// Objects that fell out of the world, in the order they did.
    pub(crate) lost: Vec<String>,
    /// [`crate::SimOptions::rolling_resistance`] (m).
    pub(crate) rolling_resistance: f64,
}

impl Objects {
    /// The index of object `name`.
    pub(crate) fn index(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|(n, _)| n == name)
    }

    /// The body of object `name`; a named error when there is none.
    pub(crate) fn handle(&self, name: &str) -> Result<RigidBodyHandle, SimError> {
        self.index(name)
            .map(|o| self.bodies[o].1)
            .ok_or_else(|| SimError::BadInput {
                what: "object",
                reason: format!("no object `{name}`"),
            })
    }

    /// The name of the object whose body is `h`.
    pub(crate) fn name_of(&self, h: RigidBodyHandle) -> Option<&str> {
        self.bodies
            .iter()
            .find(|(_, oh)| *oh == h)
            .map(|(n, _)| n.as_str())
    }

    /// The normal impulse (N·s) that fixed bodies gave object `o` in the last step and its
    /// direction (into the object, averaged over the contacts by their impulses).
    pub(crate) fn support(&self, world: &PhysicsWorld, o: usize) -> (f32, Vector) {
        let (mut impulse, mut normal) = (0.0f32, Vector::ZERO);
        for &oc in &self.colliders[o] {
            for pair in world.narrow_phase.contact_pairs_with(oc) {
                let (other, sign) = if pair.collider1 == oc {
                    (pair.collider2, -1.0)
                } else {
                    (pair.collider1, 1.0)
                };
                let fixed = world
                    .colliders
                    .get(other)
                    .and_then(|c| c.parent())
                    .and_then(|b| world.bodies.get(b))
                    .is_none_or(|b| b.is_fixed());
                if !fixed {
                    continue;
                }
                for m in pair.manifolds() {
                    let j: f32 = m.points.iter().map(|p| p.data.impulse.max(0.0)).sum();
                    impulse += j;
                    normal += m.data.normal * (sign * j);
                }
            }
        }
        (impulse, normal.normalize_or_zero())
    }

    /// Rolling resistance ([`crate::SimOptions::rolling_resistance`]): each object resting on
    /// a fixed body gets the angular impulse `b · N · dt` (`N dt` the last step's normal
    /// impulse) against its rolling (its angular velocity less the part about the contact
    /// normal), at most what stops the rolling.
    pub(crate) fn resist_rolling(&self, world: &mut PhysicsWorld) {
        let b = self.rolling_resistance as f32;
        if b <= 0.0 {
            return;
        }
        for (o, (_, h)) in self.bodies.iter().enumerate() {
            let (impulse, n) = self.support(world, o);
            if impulse <= 0.0 || n == Vector::ZERO {
                continue;
            }
            let Some(rb) = world.bodies.get_mut(*h) else {
                continue;
            };
            if !rb.is_dynamic() || !rb.is_enabled() || rb.is_sleeping() {
                continue;
            }
            let w = rb.angvel();
            let rolling = w - n * w.dot(n);
            let speed = rolling.length();
            if speed < 1e-6 {
                continue;
            }
            let axis = rolling / speed;
            // Angular impulse along `axis` per unit change of the rolling rate.
            let k = axis.dot(rb.mass_properties().effective_world_inv_inertia * axis);
            if k <= 0.0 {
                continue;
            }
            let stop = speed / k;
            rb.apply_torque_impulse(-axis * (b * impulse).min(stop), false);
        }
    }

    /// Objects that fell out of the world (off the table, past any floor) leave the
    /// simulation instead of falling forever.
    pub(crate) fn retire_lost(&mut self, world: &mut PhysicsWorld) {
        for (name, h) in &self.bodies {
            if let Some(rb) = world
                .bodies
                .get_mut(*h)
                .filter(|rb| rb.is_enabled() && rb.position().translation.z < LOST_BELOW as f32)
            {
                rb.set_enabled(false);
                self.lost.push(name.clone());
            }
        }
    }
}

impl Sim {
    /// Whether any collider of `link` is in contact with object `o`.
    pub(crate) fn touches(&self, link: LinkId, o: usize) -> bool {
        self.objects.colliders[o].iter().any(|oc| {
            self.arm.link_colliders[link.0].iter().any(|c| {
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
        let Some(o) = self.objects.index(name) else {
            return false;
        };
        let Some(g) = &self.gripper else {
            return false;
        };
        if !g.fingers.iter().all(|f| self.touches(*f, o)) {
            return false;
        }
        !self.objects.colliders[o].iter().any(|&oc| {
            self.world.narrow_phase.contact_pairs_with(oc).any(|p| {
                let other = if p.collider1 == oc {
                    p.collider2
                } else {
                    p.collider1
                };
                p.has_any_active_contact() && !self.arm.colliders.contains(&other)
            })
        })
    }

    /// Whether object `name` touches the link `link` (e.g. a finger).
    pub fn object_touches_link(&self, name: &str, link: LinkId) -> bool {
        self.objects
            .index(name)
            .is_some_and(|o| link.0 < self.arm.link_colliders.len() && self.touches(link, o))
    }

    /// Objects that fell more than 2 m below the robot's base (off the table and past any
    /// floor): they are taken out of the simulation (they keep their last pose) rather than
    /// falling forever.
    pub fn lost_objects(&self) -> &[String] {
        &self.objects.lost
    }

    /// Names of the dynamic objects.
    pub fn object_names(&self) -> Vec<&str> {
        self.objects
            .bodies
            .iter()
            .map(|(n, _)| n.as_str())
            .collect()
    }

    /// Pose and linear velocity of an object.
    pub fn object_state(&self, name: &str) -> Option<(IsometryMatrix3<f64>, Vector3<f64>)> {
        let h = self.objects.handle(name).ok()?;
        let rb = self.world.bodies.get(h)?;
        let v = rb.linvel();
        Some((
            from_pose(rb.position()),
            Vector3::new(v.x as f64, v.y as f64, v.z as f64),
        ))
    }
}
