//! Collision checking of a robot against itself and a scene (parry3d).
//!
//! A [`CollisionChecker`] is built once from a [`RobotModel`] and a [`Scene`]; queries take a
//! [`CollisionData`] workspace and allocate nothing.
//!
//! - **Broad phase**: every robot shape has a bounding sphere about its frame origin; every
//!   scene body an axis-aligned box. Only pairs whose bounds overlap (grown by the query's
//!   cutoff) reach parry's exact narrow phase.
//! - **Robot against scene**: every robot shape that some joint moves against every scene
//!   body. Shapes fixed to the base are skipped: neither they nor the scene move, and the base
//!   stands on the table it is mounted on.
//! - **Self collision**: every pair of shapes on different links, except the model's allowed
//!   pairs (its sidecar: adjacent links, hand and fingers, ...).
//! - **Attached objects**: [`CollisionChecker::attach`] moves a scene object onto a link (a
//!   grasped object): it is then checked against the scene and the robot, except the link it
//!   hangs from and the links allowed to touch that link.
//! - **Motions**: [`CollisionChecker::motion_is_valid`] checks a straight joint-space segment at
//!   a resolution chosen from a bound on how far any point of the robot can move, so that no
//!   point moves more than `resolution` between two checked configurations (see
//!   [`CollisionChecker::displacement_bound`]).

use astra_robots::geometry::to_parry_pose;
use astra_robots::{KinematicsData, KinematicsError, LinkId, RobotModel, forward_kinematics};
use nalgebra::{IsometryMatrix3, Point3, Vector3};
use parry3d::query;
use parry3d::shape::SharedShape;

use crate::scene::Scene;

/// What a checked shape belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Body {
    /// A robot link.
    Link(LinkId),
    /// A scene body by index in [`CollisionChecker::scene_names`].
    Scene(usize),
    /// An attached object by index in [`CollisionChecker::attached_names`].
    Attached(usize),
}

/// The signed distance between two shapes with its witness points and normal, all in the
/// base frame. `distance < 0` is penetration depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proximity {
    /// The first body (always part of the robot: a link or an attached object).
    pub a: Body,
    /// The second body.
    pub b: Body,
    /// Signed distance (m).
    pub distance: f64,
    /// Closest point on `a`.
    pub point_a: Point3<f64>,
    /// Closest point on `b`.
    pub point_b: Point3<f64>,
    /// Unit normal pointing from `a` to `b`.
    pub normal: Vector3<f64>,
}

/// Errors of collision queries.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CollisionError {
    /// Kinematics rejected the configuration.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// An unknown object or link name.
    #[error("unknown {kind} `{name}`")]
    Unknown {
        /// `object` or `link`.
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// A resolution that is not a positive number.
    #[error("invalid motion-check resolution {0} (must be positive)")]
    Resolution(f64),
}

#[derive(Debug, Clone)]
struct RobotShape {
    body: Body,
    link: LinkId,
    /// `X_LG`.
    origin: IsometryMatrix3<f64>,
    shape: SharedShape,
    radius: f64,
    /// Per configuration index: the most any point of the shape moves per unit of that joint.
    lever: Vec<f64>,
}

#[derive(Debug, Clone)]
struct EnvShape {
    x: IsometryMatrix3<f64>,
    pose: parry3d::math::Pose,
    shape: SharedShape,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

/// Workspace of collision queries: kinematics and per-shape world poses.
#[derive(Debug, Clone)]
pub struct CollisionData {
    kin: KinematicsData,
    centers: Vec<Vector3<f64>>,
    poses: Vec<Option<parry3d::math::Pose>>,
    /// Scratch configuration for motion checks.
    interp: Vec<f64>,
}

/// Collision checker over a robot model and a scene.
#[derive(Debug, Clone)]
pub struct CollisionChecker {
    model: RobotModel,
    robot: Vec<RobotShape>,
    env: Vec<EnvShape>,
    env_names: Vec<String>,
    attached_names: Vec<String>,
    self_pairs: Vec<(usize, usize)>,
    /// Robot shapes that some joint moves (derived in `rebuild`).
    moving: Vec<usize>,
}

impl CollisionChecker {
    /// A checker for `model` in `scene` (obstacles and objects are all obstacles).
    ///
    /// ```
    /// use astra_control::{CollisionChecker, Scene};
    /// let panda = astra_robots::panda();
    /// let scene = Scene::from_toml_str(r#"
    ///     [[obstacle]]
    ///     name = "table"
    ///     shape = "box"
    ///     size = [1.0, 1.0, 0.04]
    ///     position = [0.5, 0.0, -0.02]
    /// "#, "<example>", None)?;
    /// let checker = CollisionChecker::new(&panda, &scene);
    /// let mut data = checker.data();
    /// let ready = panda.configuration("ready").unwrap();
    /// assert!(!checker.in_collision(&mut data, ready)?);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(model: &RobotModel, scene: &Scene) -> Self {
        let mut robot = Vec::new();
        for c in model.collision_shapes() {
            robot.push(RobotShape {
                body: Body::Link(c.link),
                link: c.link,
                origin: c.origin,
                shape: c.shape.clone(),
                radius: c.geometry.bounding_radius(),
                lever: Vec::new(),
            });
        }
        let mut checker = Self {
            model: model.clone(),
            robot,
            env: Vec::new(),
            env_names: Vec::new(),
            attached_names: Vec::new(),
            self_pairs: Vec::new(),
            moving: Vec::new(),
        };
        for b in scene.bodies() {
            checker.push_env(&b.name, b.pose, b.shape.clone());
        }
        checker.rebuild();
        checker
    }

    fn push_env(&mut self, name: &str, pose: IsometryMatrix3<f64>, shape: SharedShape) {
        let p = to_parry_pose(&pose);
        let aabb = shape.compute_aabb(&p);
        let v = |x: parry3d::math::Vector| Vector3::new(x.x as f64, x.y as f64, x.z as f64);
        self.env.push(EnvShape {
            x: pose,
            pose: p,
            shape,
            lo: v(aabb.mins),
            hi: v(aabb.maxs),
        });
        self.env_names.push(name.to_string());
    }

    /// Recomputes the self pairs and lever arms after the shape list changed.
    fn rebuild(&mut self) {
        let n = self.robot.len();
        self.self_pairs.clear();
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (&self.robot[i], &self.robot[j]);
                let allowed = match (a.body, b.body) {
                    (Body::Link(la), Body::Link(lb)) => self.model.is_collision_allowed(la, lb),
                    // An attached object touches its own link and the links allowed to touch it.
                    _ => self.model.is_collision_allowed(a.link, b.link),
                };
                if !allowed {
                    self.self_pairs.push((i, j));
                }
            }
        }
        for s in 0..n {
            let lever = lever_arms(
                &self.model,
                self.robot[s].link,
                &self.robot[s].origin,
                self.robot[s].radius,
            );
            self.robot[s].lever = lever;
        }
        self.moving = (0..n)
            .filter(|i| self.robot[*i].lever.iter().any(|l| *l > 0.0))
            .collect();
    }

    /// A workspace for this checker. (One made before an [`CollisionChecker::attach`] still
    /// works: it grows once on its next use.)
    pub fn data(&self) -> CollisionData {
        CollisionData {
            kin: KinematicsData::new(&self.model),
            centers: vec![Vector3::zeros(); self.robot.len()],
            poses: vec![None; self.robot.len()],
            interp: vec![0.0; self.model.nq()],
        }
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Names of the scene bodies, indexed like [`Body::Scene`].
    pub fn scene_names(&self) -> &[String] {
        &self.env_names
    }

    /// Names of the attached objects, indexed like [`Body::Attached`].
    pub fn attached_names(&self) -> &[String] {
        &self.attached_names
    }

    /// A readable name of a body.
    pub fn body_name(&self, body: Body) -> &str {
        match body {
            Body::Link(l) => &self.model.link(l).name,
            Body::Scene(i) => &self.env_names[i],
            Body::Attached(i) => &self.attached_names[i],
        }
    }

    /// Attaches the scene body `object` to `link` at its pose in configuration `q` (a grasp):
    /// from now on it moves with the link and is checked against the scene and the robot.
    pub fn attach(&mut self, object: &str, link: &str, q: &[f64]) -> Result<(), CollisionError> {
        let idx = self
            .env_names
            .iter()
            .position(|n| n == object)
            .ok_or_else(|| CollisionError::Unknown {
                kind: "object",
                name: object.to_string(),
            })?;
        let link_id = self
            .model
            .link_id(link)
            .map_err(|_| CollisionError::Unknown {
                kind: "link",
                name: link.to_string(),
            })?;
        let mut kin = KinematicsData::new(&self.model);
        forward_kinematics(&self.model, &mut kin, q)?;
        let env = self.env.remove(idx);
        let name = self.env_names.remove(idx);
        let x_wo = env.x;
        let origin = kin.pose(link_id).inverse() * x_wo;
        let radius = {
            // Bounding sphere about the object's frame origin from its local AABB.
            let local = env.shape.compute_local_aabb();
            let m = local.mins.abs().max(local.maxs.abs());
            (m.x as f64).hypot(m.y as f64).hypot(m.z as f64)
        };
        self.attached_names.push(name);
        self.robot.push(RobotShape {
            body: Body::Attached(self.attached_names.len() - 1),
            link: link_id,
            origin,
            shape: env.shape,
            radius,
            lever: Vec::new(),
        });
        self.rebuild();
        Ok(())
    }

    /// Robot shapes that some joint moves. Shapes fixed to the base are never checked against
    /// the scene: neither moves, and the base stands on the table it is mounted on.
    fn moving(&self) -> impl Iterator<Item = usize> + '_ {
        self.moving.iter().copied()
    }

    /// Updates the world placement of every robot shape's bounding sphere for `q`.
    fn update(&self, data: &mut CollisionData, q: &[f64]) -> Result<(), CollisionError> {
        if data.centers.len() != self.robot.len() {
            // A workspace made before an `attach`: grow it once.
            data.centers.resize(self.robot.len(), Vector3::zeros());
            data.poses.resize(self.robot.len(), None);
        }
        forward_kinematics(&self.model, &mut data.kin, q)?;
        for (i, s) in self.robot.iter().enumerate() {
            let x = data.kin.pose(s.link);
            data.centers[i] = x.rotation * s.origin.translation.vector + x.translation.vector;
            data.poses[i] = None;
        }
        Ok(())
    }

    fn pose(&self, data: &mut CollisionData, i: usize) -> parry3d::math::Pose {
        if let Some(p) = data.poses[i] {
            return p;
        }
        let s = &self.robot[i];
        let p = to_parry_pose(&(data.kin.pose(s.link) * s.origin));
        data.poses[i] = Some(p);
        p
    }

    fn near_env(&self, data: &CollisionData, i: usize, e: &EnvShape, margin: f64) -> bool {
        let c = data.centers[i];
        let r = self.robot[i].radius + margin;
        let d = (e.lo - c).sup(&Vector3::zeros()) + (c - e.hi).sup(&Vector3::zeros());
        d.norm_squared() <= r * r
    }

    fn near_self(&self, data: &CollisionData, i: usize, j: usize, margin: f64) -> bool {
        let r = self.robot[i].radius + self.robot[j].radius + margin;
        (data.centers[i] - data.centers[j]).norm_squared() <= r * r
    }

    /// Whether anything collides at `q`: the robot (and attached objects) against the scene, or
    /// against itself outside the allowed pairs.
    pub fn in_collision(
        &self,
        data: &mut CollisionData,
        q: &[f64],
    ) -> Result<bool, CollisionError> {
        Ok(self.first_collision(data, q)?.is_some())
    }

    /// The first colliding pair found at `q`, if any.
    pub fn first_collision(
        &self,
        data: &mut CollisionData,
        q: &[f64],
    ) -> Result<Option<(Body, Body)>, CollisionError> {
        self.update(data, q)?;
        for i in self.moving() {
            for (k, e) in self.env.iter().enumerate() {
                if self.near_env(data, i, e, 0.0) {
                    let p = self.pose(data, i);
                    if intersects(&p, &self.robot[i].shape, &e.pose, &e.shape) {
                        return Ok(Some((self.robot[i].body, Body::Scene(k))));
                    }
                }
            }
        }
        for &(i, j) in &self.self_pairs {
            if self.near_self(data, i, j, 0.0) {
                let (pi, pj) = (self.pose(data, i), self.pose(data, j));
                if intersects(&pi, &self.robot[i].shape, &pj, &self.robot[j].shape) {
                    return Ok(Some((self.robot[i].body, self.robot[j].body)));
                }
            }
        }
        Ok(None)
    }

    /// Every robot/scene and robot/robot pair whose signed distance is below `cutoff`, with
    /// witness points and normal (what the IK QP turns into velocity-damper constraints),
    /// written into `out` (cleared first; its capacity is reused). Pairs are per shape, so one
    /// link may appear several times.
    pub fn proximities(
        &self,
        data: &mut CollisionData,
        q: &[f64],
        cutoff: f64,
        out: &mut Vec<Proximity>,
    ) -> Result<(), CollisionError> {
        self.update(data, q)?;
        out.clear();
        for i in self.moving() {
            for (k, e) in self.env.iter().enumerate() {
                if self.near_env(data, i, e, cutoff) {
                    let p = self.pose(data, i);
                    if let Some(c) = contact(&p, &self.robot[i].shape, &e.pose, &e.shape, cutoff) {
                        out.push(c.with_bodies(self.robot[i].body, Body::Scene(k)));
                    }
                }
            }
        }
        for &(i, j) in &self.self_pairs {
            if self.near_self(data, i, j, cutoff) {
                let (pi, pj) = (self.pose(data, i), self.pose(data, j));
                if let Some(c) =
                    contact(&pi, &self.robot[i].shape, &pj, &self.robot[j].shape, cutoff)
                {
                    out.push(c.with_bodies(self.robot[i].body, self.robot[j].body));
                }
            }
        }
        Ok(())
    }

    /// The most any point of the robot (attached objects included) can move along the straight
    /// joint-space segment from `q0` to `q1`: `max_s Σ_i ρ_si |q1_i − q0_i|`, where `ρ_si`
    /// bounds the distance of shape `s` from joint `i`'s axis by the lengths of the rigid
    /// offsets between them (plus, for prismatic joints downstream, their full travel) and the
    /// shape's bounding radius. It holds for every configuration, so it bounds the motion of
    /// every sub-segment too.
    pub fn displacement_bound(&self, q0: &[f64], q1: &[f64]) -> f64 {
        self.robot
            .iter()
            .map(|s| {
                s.lever
                    .iter()
                    .zip(q0.iter().zip(q1))
                    .map(|(r, (a, b))| r * (b - a).abs())
                    .sum::<f64>()
            })
            .fold(0.0, f64::max)
    }

    /// Whether the straight joint-space motion from `q0` to `q1` is collision-free, checked at
    /// `n + 1` evenly spaced configurations with `n = ceil(displacement_bound / resolution)`:
    /// no point of the robot moves more than `resolution` between two checks. With the Panda's
    /// shapes inflated by its 1 cm safety margin and a resolution of at most 1 cm, the true
    /// (uninflated) arm therefore never touches an obstacle between the checks; the finger
    /// boxes carry no margin, so for them the guarantee is penetration ≤ `resolution / 2`.
    /// Returns `None` when the motion is valid, else `Some(t)`: the interpolation parameter
    /// `t ∈ [0, 1]` of the first colliding configuration checked.
    pub fn first_collision_on_motion(
        &self,
        data: &mut CollisionData,
        q0: &[f64],
        q1: &[f64],
        resolution: f64,
    ) -> Result<Option<f64>, CollisionError> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(CollisionError::Resolution(resolution));
        }
        let n = (self.displacement_bound(q0, q1) / resolution)
            .ceil()
            .max(1.0) as usize;
        let mut q = std::mem::take(&mut data.interp);
        q.resize(q0.len().min(q1.len()), 0.0);
        let mut result = None;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            for (i, v) in q.iter_mut().enumerate() {
                *v = q0[i] + t * (q1[i] - q0[i]);
            }
            if self.in_collision(data, &q)? {
                result = Some(t);
                break;
            }
        }
        data.interp = q;
        Ok(result)
    }

    /// Whether the straight joint-space motion from `q0` to `q1` is collision-free (see
    /// [`CollisionChecker::first_collision_on_motion`] for the guarantee).
    pub fn motion_is_valid(
        &self,
        data: &mut CollisionData,
        q0: &[f64],
        q1: &[f64],
        resolution: f64,
    ) -> Result<bool, CollisionError> {
        Ok(self
            .first_collision_on_motion(data, q0, q1, resolution)?
            .is_none())
    }
}

/// Per configuration index, a bound on the distance from that joint's axis to any point of a
/// shape (on `link`, at `origin`, with bounding radius `radius`); 1 for prismatic joints.
fn lever_arms(
    model: &RobotModel,
    link: LinkId,
    origin: &IsometryMatrix3<f64>,
    radius: f64,
) -> Vec<f64> {
    let mut lever = vec![0.0; model.nq()];
    // Walk from the shape up to the root, accumulating the rigid distance below each joint.
    let mut reach = origin.translation.vector.norm() + radius;
    let mut cur = link;
    while let Some(jid) = model.link(cur).parent_joint {
        let j = model.joint(jid);
        let dof = j
            .dof
            .or_else(|| j.mimic.and_then(|m| model.joint(m.joint).dof));
        let gain = j.mimic.map_or(1.0, |m| m.multiplier.abs());
        if let (Some(d), Some(l)) = (dof, j.limits) {
            match j.kind {
                astra_robots::JointKind::Prismatic => {
                    lever[d] += gain;
                    reach += l.lower.abs().max(l.upper.abs());
                }
                _ => lever[d] += gain * reach,
            }
        }
        reach += j.origin.translation.vector.norm();
        cur = j.parent;
    }
    lever
}

fn intersects(
    p1: &parry3d::math::Pose,
    s1: &SharedShape,
    p2: &parry3d::math::Pose,
    s2: &SharedShape,
) -> bool {
    // Every shape pair the model and scenes can hold (convex primitives and hulls) is
    // supported; an unsupported pair is treated as colliding, the safe answer.
    query::intersection_test(p1, s1.as_ref(), p2, s2.as_ref()).map_or(true, |r| r.intersecting)
}

struct RawContact {
    distance: f64,
    point_a: Point3<f64>,
    point_b: Point3<f64>,
    normal: Vector3<f64>,
}

impl RawContact {
    fn with_bodies(self, a: Body, b: Body) -> Proximity {
        Proximity {
            a,
            b,
            distance: self.distance,
            point_a: self.point_a,
            point_b: self.point_b,
            normal: self.normal,
        }
    }
}

fn contact(
    p1: &parry3d::math::Pose,
    s1: &SharedShape,
    p2: &parry3d::math::Pose,
    s2: &SharedShape,
    cutoff: f64,
) -> Option<RawContact> {
    let c = query::contact(p1, s1.as_ref(), p2, s2.as_ref(), cutoff as f32).ok()??;
    let v = |x: parry3d::math::Vector| Vector3::new(x.x as f64, x.y as f64, x.z as f64);
    Some(RawContact {
        distance: c.dist as f64,
        point_a: Point3::from(v(c.point1)),
        point_b: Point3::from(v(c.point2)),
        normal: v(c.normal1),
    })
}
