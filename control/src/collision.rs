//! Collision checking of a robot against itself and a scene (parry3d).
//!
//! A [`CollisionChecker`] is built once from a [`RobotModel`] and a [`Scene`]; queries take a
//! [`CollisionData`] workspace and allocate nothing.
//!
//! - **Broad phase**: two levels of bounding spheres on the robot (one per body, i.e. link or
//!   attached object, then one per shape, each about its frame origin) against the scene
//!   bodies' axis-aligned boxes (tested eight at a time, branch-free) and against each other.
//!   Only pairs whose bounds overlap (grown by the query's cutoff) reach the narrow phase.
//! - **Narrow phase**: capsules and spheres against capsules, spheres and boxes are exact f64
//!   segment–segment and segment–box distances (`narrow.rs`); other pairs (box–box, cylinders,
//!   hulls) go to parry3d. (parry's f32 GJK *distances* were seen millimetres long on such
//!   pairs, which is one more reason for the exact paths.)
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
use astra_robots::{
    Geometry, KinematicsData, KinematicsError, LinkId, RobotModel, forward_kinematics,
};
use std::ops::ControlFlow;

use nalgebra::{IsometryMatrix3, Point3, Vector3};
use parry3d::query;
use parry3d::shape::SharedShape;

use crate::narrow::{self, Placed, Prim};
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

/// The second shape of a checked pair.
#[derive(Debug, Clone, Copy)]
enum Other {
    Env(usize),
    Robot(usize),
}

#[derive(Debug, Clone)]
struct RobotShape {
    body: Body,
    link: LinkId,
    /// `X_LG`.
    origin: IsometryMatrix3<f64>,
    shape: SharedShape,
    /// The shape against the robot's other shapes: a rounded mesh grown by [`SELF_BORDER_M`]
    /// instead of its radius; `shape` for everything else.
    self_shape: SharedShape,
    prim: Prim,
    radius: f64,
    /// Per configuration index: the most any point of the shape moves per unit of that joint.
    lever: Vec<f64>,
    /// A hull's enclosing capsule, for shapes without a fast path of their own.
    bound: Option<Bound>,
}

/// The enclosing capsule of a robot shape that is a convex hull, rounded or not
/// ([`astra_robots::Geometry::RoundedMesh`], `ConvexMesh`, `ConvexHull`): its core segment
/// `a`–`b` and radius `core` in the shape frame ([`narrow::enclosing_capsule`] of the hull's
/// points), grown by the hull's border against the scene (`border`) or the robot's own shapes
/// (`self_border`, [`SELF_BORDER_M`]). It contains the shape, so where it misses the other
/// shape (both exact f64 paths), so does the shape, and parry's GJK on the hull is spared;
/// where it meets it, parry decides. The answer is parry's wherever parry is right; where it
/// is not (its f32 GJK on these hulls: BENCHMARKS.md, "The mesh model"), the capsule's exact
/// one.
#[derive(Debug, Clone, Copy)]
struct Bound {
    a: Vector3<f64>,
    b: Vector3<f64>,
    core: f64,
    border: f64,
    self_border: f64,
}

impl Bound {
    fn of(geometry: &astra_robots::Geometry) -> Option<Self> {
        let (points, border) = match geometry {
            astra_robots::Geometry::RoundedMesh { points, radius, .. } => (points, *radius),
            astra_robots::Geometry::ConvexMesh { points, .. }
            | astra_robots::Geometry::ConvexHull { points } => (points, 0.0),
            _ => return None,
        };
        let (a, b, core) = narrow::enclosing_capsule(points)?;
        // As `self_shape` grows it against the robot.
        let self_border = if border > SELF_BORDER_M {
            SELF_BORDER_M
        } else {
            border
        };
        Some(Self {
            a,
            b,
            core,
            border,
            self_border,
        })
    }
}

#[derive(Debug, Clone)]
struct EnvShape {
    x: IsometryMatrix3<f64>,
    pose: parry3d::math::Pose,
    shape: SharedShape,
    prim: Prim,
    placed: Placed,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

/// Shapes of one body (a link or an attached object) under one bounding sphere: the first
/// level of the broad phase.
#[derive(Debug, Clone)]
struct Group {
    link: LinkId,
    /// Sphere centre in the link frame.
    center: Vector3<f64>,
    radius: f64,
    /// Its shapes (indices into `robot`).
    shapes: Vec<usize>,
    /// Whether some joint moves it.
    moving: bool,
    /// The joints that move it, root first: what the adaptive motion check needs.
    chain: Vec<ChainJoint>,
}

/// A joint above a group, for the adaptive motion-check bound.
#[derive(Debug, Clone)]
struct ChainJoint {
    /// The configuration index that drives it.
    dof: usize,
    /// Index into [`CollisionChecker::axis_joints`].
    slot: usize,
    /// |mimic multiplier| (1 for an independent joint).
    gain: f64,
    prismatic: bool,
    /// Static bound of the distance from this axis to any point of the group.
    lever: f64,
}

/// The shape pairs of two groups that are checked against each other.
#[derive(Debug, Clone)]
struct GroupPair {
    a: usize,
    b: usize,
    /// Range in `self_pairs`.
    pairs: std::ops::Range<usize>,
}

/// Workspace of collision queries: kinematics and per-shape world poses.
#[derive(Debug, Clone)]
pub struct CollisionData {
    kin: KinematicsData,
    centers: Vec<Vector3<f64>>,
    group_centers: Vec<Vector3<f64>>,
    poses: Vec<parry3d::math::Pose>,
    placed: Vec<Placed>,
    /// The query `poses[i]` / `placed[i]` were computed for (compared with `query`).
    pose_stamp: Vec<u64>,
    placed_stamp: Vec<u64>,
    /// Counts queries, so that cached per-shape values need no reset.
    query: u64,
    /// Scratch configuration for motion checks.
    interp: Vec<f64>,
    /// Motion-check scratch: per group β and the smallest step it can force, groups in
    /// order of that step, per axis slot the world axis and origin.
    betas: Vec<f64>,
    alphas: Vec<f64>,
    alpha_max: Vec<f64>,
    floor_steps: Vec<f64>,
    order: Vec<usize>,
    axes: Vec<(Vector3<f64>, Vector3<f64>)>,
}

/// Collision checker over a robot model and a scene.
#[derive(Debug, Clone)]
pub struct CollisionChecker {
    model: RobotModel,
    robot: Vec<RobotShape>,
    env: Vec<EnvShape>,
    env_names: Vec<String>,
    attached_names: Vec<String>,
    /// Every joint some group's chain uses: child link and axis in the child frame.
    axis_joints: Vec<(LinkId, Vector3<f64>)>,
    /// Shape pairs checked for self collision, ordered by group pair.
    self_pairs: Vec<(usize, usize)>,
    groups: Vec<Group>,
    group_pairs: Vec<GroupPair>,
    /// The scene bodies' bounding boxes, struct-of-arrays, f32, padded to whole lanes.
    env_bounds: EnvBounds,
}

/// How much a rounded mesh ([`astra_robots::Geometry::RoundedMesh`], the mesh model
/// `astra_robots::panda_meshes`) is grown against the robot's own shapes and what it holds,
/// instead of its radius (the safety margin, which stays against the scene): the arm's own
/// kinematics is exact, so the margin for what is uncertain about the world is not needed
/// there, and the full margin on both sides makes the hulls of links 5 and 7 overlap near
/// `ready` (their real hulls touch in 6 % of random configurations, grown by 1 cm each in
/// 23 %). Half the motion check's default resolution (5 mm): the real hulls stay apart between
/// two checked configurations.
pub const SELF_BORDER_M: f64 = 0.0025;

/// `shape` of `geometry` against the robot's own shapes ([`SELF_BORDER_M`]).
fn self_shape(geometry: &astra_robots::Geometry, shape: &SharedShape) -> SharedShape {
    match geometry {
        astra_robots::Geometry::RoundedMesh { radius, .. } if *radius > SELF_BORDER_M => {
            astra_robots::geometry::rounded_hull_with_border(shape, SELF_BORDER_M)
                .unwrap_or_else(|| shape.clone())
        }
        _ => shape.clone(),
    }
}

/// Lanes of the vectorised sphere-against-boxes test.
const LANES: usize = 8;

/// Scene bounding boxes as struct-of-arrays in f32 (rounded outwards by 10 µm, so the test
/// stays conservative), padded with empty boxes to a multiple of [`LANES`]: one group's
/// sphere is tested against [`LANES`] boxes at a time, branch-free, which the compiler
/// vectorises.
#[derive(Debug, Clone, Default)]
struct EnvBounds {
    lo: [Vec<f32>; 3],
    hi: [Vec<f32>; 3],
}

impl EnvBounds {
    fn new(env: &[EnvShape]) -> Self {
        const OUT: f32 = 1e-5;
        let n = env.len().div_ceil(LANES) * LANES;
        let mut b = EnvBounds::default();
        for a in 0..3 {
            b.lo[a] = vec![f32::INFINITY; n];
            b.hi[a] = vec![f32::NEG_INFINITY; n];
            for (k, e) in env.iter().enumerate() {
                b.lo[a][k] = e.lo[a] as f32 - OUT;
                b.hi[a][k] = e.hi[a] as f32 + OUT;
            }
        }
        b
    }

    /// Bit `k` of the result for box `start + k` of the lane block at `start`: whether the
    /// sphere (`c`, `r`) meets it.
    #[inline]
    fn block(&self, start: usize, c: &Vector3<f64>, r: f64) -> u32 {
        let (cx, cy, cz) = (c.x as f32, c.y as f32, c.z as f32);
        // Round the radius up so that f32 never loses a contact.
        let r = r as f32 * (1.0 + 1e-6) + 1e-5;
        let r2 = r * r;
        let lo = |a: usize| &self.lo[a][start..start + LANES];
        let hi = |a: usize| &self.hi[a][start..start + LANES];
        let (lx, ly, lz, hx, hy, hz) = (lo(0), lo(1), lo(2), hi(0), hi(1), hi(2));
        let mut mask = 0u32;
        for k in 0..LANES {
            let dx = (lx[k] - cx).max(0.0) + (cx - hx[k]).max(0.0);
            let dy = (ly[k] - cy).max(0.0) + (cy - hy[k]).max(0.0);
            let dz = (lz[k] - cz).max(0.0) + (cz - hz[k]).max(0.0);
            mask |= u32::from(dx * dx + dy * dy + dz * dz <= r2) << k;
        }
        mask
    }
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
        let mut checker = Self::robot_alone(model);
        checker.set_scene(scene);
        checker
    }

    /// The robot's own shapes, no scene (not yet rebuilt).
    fn robot_alone(model: &RobotModel) -> Self {
        let mut robot = Vec::new();
        for c in model.collision_shapes() {
            robot.push(RobotShape {
                body: Body::Link(c.link),
                link: c.link,
                origin: c.origin,
                shape: c.shape.clone(),
                self_shape: self_shape(&c.geometry, &c.shape),
                prim: Prim::of(&c.geometry),
                radius: c.geometry.bounding_radius(),
                lever: Vec::new(),
                bound: match Prim::of(&c.geometry) {
                    Prim::Other => Bound::of(&c.geometry),
                    _ => None,
                },
            });
        }
        Self {
            model: model.clone(),
            robot,
            env: Vec::new(),
            env_names: Vec::new(),
            attached_names: Vec::new(),
            self_pairs: Vec::new(),
            groups: Vec::new(),
            group_pairs: Vec::new(),
            axis_joints: Vec::new(),
            env_bounds: EnvBounds::default(),
        }
    }

    /// Checks against `scene` from now on, with nothing attached: the checker is then the one
    /// [`CollisionChecker::new`] builds for `scene` (the scene as it is at a decision, a body
    /// left out, another object in the hand: one checker, and one planner, per episode).
    /// Workspaces ([`CollisionChecker::data`]) made before should be made again.
    pub fn set_scene(&mut self, scene: &Scene) {
        self.robot.retain(|s| matches!(s.body, Body::Link(_)));
        self.attached_names.clear();
        self.env.clear();
        self.env_names.clear();
        for b in scene.bodies() {
            if let Geometry::Compound { .. } = b.geometry {
                // One entry per convex part, so each gets the exact narrow phase and its own
                // bounds; they share the body's name.
                for (x, g) in b.geometry.convex_parts() {
                    if let Some(shape) = g.to_parry() {
                        self.push_env(&b.name, b.pose * x, shape, Prim::of(g));
                    }
                }
            } else {
                self.push_env(&b.name, b.pose, b.shape.clone(), Prim::of(&b.geometry));
            }
        }
        self.rebuild();
    }

    fn push_env(&mut self, name: &str, pose: IsometryMatrix3<f64>, shape: SharedShape, prim: Prim) {
        let p = to_parry_pose(&pose);
        let aabb = shape.compute_aabb(&p);
        let v = |x: parry3d::math::Vector| Vector3::new(x.x as f64, x.y as f64, x.z as f64);
        self.env.push(EnvShape {
            x: pose,
            pose: p,
            shape,
            prim,
            placed: prim.place(&pose),
            lo: v(aabb.mins),
            hi: v(aabb.maxs),
        });
        self.env_names.push(name.to_string());
    }

    /// Recomputes the groups, self pairs and lever arms after the shape list changed.
    fn rebuild(&mut self) {
        self.env_bounds = EnvBounds::new(&self.env);
        let n = self.robot.len();
        for s in 0..n {
            let lever = lever_arms(
                &self.model,
                self.robot[s].link,
                &self.robot[s].origin,
                self.robot[s].radius,
            );
            self.robot[s].lever = lever;
        }
        // One group per body, its sphere around the midpoint of its shapes' sphere bounds.
        let mut bodies: Vec<Body> = Vec::new();
        for s in &self.robot {
            if !bodies.contains(&s.body) {
                bodies.push(s.body);
            }
        }
        let mut axis_joints = Vec::new();
        self.groups = bodies
            .iter()
            .map(|body| {
                let shapes: Vec<usize> = (0..n).filter(|i| self.robot[*i].body == *body).collect();
                let (mut lo, mut hi) = (
                    Vector3::repeat(f64::INFINITY),
                    Vector3::repeat(-f64::INFINITY),
                );
                for &i in &shapes {
                    let (c, r) = (
                        self.robot[i].origin.translation.vector,
                        self.robot[i].radius,
                    );
                    lo = lo.inf(&(c.add_scalar(-r)));
                    hi = hi.sup(&(c.add_scalar(r)));
                }
                let center = (lo + hi) / 2.0;
                let radius = shapes
                    .iter()
                    .map(|&i| {
                        (self.robot[i].origin.translation.vector - center).norm()
                            + self.robot[i].radius
                    })
                    .fold(0.0, f64::max);
                let moving = shapes
                    .iter()
                    .any(|&i| self.robot[i].lever.iter().any(|l| *l > 0.0));
                let link = self.robot[shapes[0]].link;
                let chain = group_chain(&self.model, link, center, radius, &mut axis_joints);
                Group {
                    link,
                    center,
                    radius,
                    shapes,
                    moving,
                    chain,
                }
            })
            .collect();
        self.axis_joints = axis_joints;
        self.self_pairs.clear();
        self.group_pairs.clear();
        for ga in 0..self.groups.len() {
            for gb in ga + 1..self.groups.len() {
                let start = self.self_pairs.len();
                for &i in &self.groups[ga].shapes {
                    for &j in &self.groups[gb].shapes {
                        let (a, b) = (&self.robot[i], &self.robot[j]);
                        let allowed = match (a.body, b.body) {
                            (Body::Link(la), Body::Link(lb)) => {
                                self.model.is_collision_allowed(la, lb)
                            }
                            // An attached object touches its own link and the links allowed to
                            // touch it.
                            _ => self.model.is_collision_allowed(a.link, b.link),
                        };
                        if !allowed {
                            self.self_pairs.push((i, j));
                        }
                    }
                }
                if self.self_pairs.len() > start {
                    self.group_pairs.push(GroupPair {
                        a: ga,
                        b: gb,
                        pairs: start..self.self_pairs.len(),
                    });
                }
            }
        }
    }

    /// A workspace for this checker. (One made before an [`CollisionChecker::attach`] still
    /// works: it grows once on its next use.)
    pub fn data(&self) -> CollisionData {
        CollisionData {
            kin: KinematicsData::new(&self.model),
            centers: vec![Vector3::zeros(); self.robot.len()],
            group_centers: vec![Vector3::zeros(); self.groups.len()],
            poses: vec![parry3d::math::Pose::IDENTITY; self.robot.len()],
            placed: vec![Placed::Other; self.robot.len()],
            pose_stamp: vec![0; self.robot.len()],
            placed_stamp: vec![0; self.robot.len()],
            query: 0,
            interp: vec![0.0; self.model.nq()],
            betas: Vec::with_capacity(self.groups.len()),
            alphas: Vec::with_capacity(self.groups.len()),
            alpha_max: Vec::with_capacity(self.groups.len()),
            floor_steps: Vec::with_capacity(self.groups.len()),
            order: Vec::with_capacity(self.groups.len()),
            axes: Vec::with_capacity(self.axis_joints.len()),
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

    /// The link a body moves with: a link itself, or the link an attached object hangs from;
    /// `None` for scene bodies.
    pub fn body_link(&self, body: Body) -> Option<LinkId> {
        match body {
            Body::Link(l) => Some(l),
            Body::Attached(_) => self.robot.iter().find(|s| s.body == body).map(|s| s.link),
            Body::Scene(_) => None,
        }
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
        let x_lw = kin.pose(link_id).inverse();
        // Every part of the object (a compound has one scene entry per part).
        let mut at = Some(idx);
        while let Some(idx) = at {
            let env = self.env.remove(idx);
            let name = self.env_names.remove(idx);
            let origin = x_lw * env.x;
            let radius = {
                // Bounding sphere about the part's frame origin from its local AABB.
                let local = env.shape.compute_local_aabb();
                let m = local.mins.abs().max(local.maxs.abs());
                (m.x as f64).hypot(m.y as f64).hypot(m.z as f64)
            };
            self.attached_names.push(name);
            self.robot.push(RobotShape {
                body: Body::Attached(self.attached_names.len() - 1),
                link: link_id,
                origin,
                self_shape: env.shape.clone(),
                shape: env.shape,
                prim: env.prim,
                radius,
                lever: Vec::new(),
                bound: None,
            });
            at = self.env_names.iter().position(|n| n == object);
        }
        self.rebuild();
        Ok(())
    }

    /// Updates the world placement of every robot shape's bounding sphere for `q`.
    fn update(&self, data: &mut CollisionData, q: &[f64]) -> Result<(), CollisionError> {
        if data.centers.len() != self.robot.len() {
            // A workspace made before an `attach`: grow it once.
            data.centers.resize(self.robot.len(), Vector3::zeros());
            data.poses
                .resize(self.robot.len(), parry3d::math::Pose::IDENTITY);
            data.placed.resize(self.robot.len(), Placed::Other);
            data.pose_stamp.resize(self.robot.len(), 0);
            data.placed_stamp.resize(self.robot.len(), 0);
            data.group_centers
                .resize(self.groups.len(), Vector3::zeros());
        }
        forward_kinematics(&self.model, &mut data.kin, q)?;
        data.query += 1;
        for (g, group) in self.groups.iter().enumerate() {
            let x = data.kin.pose(group.link);
            data.group_centers[g] = x.rotation * group.center + x.translation.vector;
            if let [i] = group.shapes[..] {
                // A lone shape's sphere is its group's sphere.
                data.centers[i] = data.group_centers[g];
            } else {
                for &i in &group.shapes {
                    let o = &self.robot[i].origin.translation.vector;
                    data.centers[i] = x.rotation * o + x.translation.vector;
                }
            }
        }
        Ok(())
    }

    fn pose(&self, data: &mut CollisionData, i: usize) -> parry3d::math::Pose {
        if data.pose_stamp[i] == data.query {
            return data.poses[i];
        }
        let s = &self.robot[i];
        let p = to_parry_pose(&(data.kin.pose(s.link) * s.origin));
        data.poses[i] = p;
        data.pose_stamp[i] = data.query;
        p
    }

    fn ensure_placed(&self, data: &mut CollisionData, i: usize) {
        if data.placed_stamp[i] != data.query {
            let s = &self.robot[i];
            data.placed[i] = s.prim.place(&(data.kin.pose(s.link) * s.origin));
            data.placed_stamp[i] = data.query;
        }
    }

    /// The fast-path core distance of robot shape `i` and `other`, if there is one.
    fn pair_core(&self, data: &mut CollisionData, i: usize, other: Other) -> Option<narrow::Core> {
        self.ensure_placed(data, i);
        let b = match other {
            Other::Env(k) => &self.env[k].placed,
            Other::Robot(j) => {
                self.ensure_placed(data, j);
                &data.placed[j]
            }
        };
        narrow::core(&data.placed[i], b)
    }

    fn other_parry(
        &self,
        data: &mut CollisionData,
        other: Other,
    ) -> (parry3d::math::Pose, &SharedShape) {
        match other {
            Other::Env(k) => (self.env[k].pose, &self.env[k].shape),
            Other::Robot(j) => (self.pose(data, j), &self.robot[j].self_shape),
        }
    }

    /// Robot shape `i` as it meets `other`: against the robot's own shapes, its
    /// [`RobotShape::self_shape`].
    fn own_parry(&self, i: usize, other: Other) -> &SharedShape {
        match other {
            Other::Env(_) => &self.robot[i].shape,
            Other::Robot(_) => &self.robot[i].self_shape,
        }
    }

    /// Robot shape `i` as the exact paths see it against `other`: its [`Bound`] grown by the
    /// border that applies, else its primitive.
    fn placed_or_bound(&self, data: &mut CollisionData, i: usize, other: Other) -> Placed {
        let s = &self.robot[i];
        match s.bound {
            Some(b) => {
                let x = data.kin.pose(s.link) * s.origin;
                let border = match other {
                    Other::Env(_) => b.border,
                    Other::Robot(_) => b.self_border,
                };
                Placed::Swept {
                    p: x.transform_point(&Point3::from(b.a)).coords,
                    q: x.transform_point(&Point3::from(b.b)).coords,
                    radius: b.core + border,
                }
            }
            None => {
                self.ensure_placed(data, i);
                data.placed[i]
            }
        }
    }

    /// Whether a [`Bound`] shows robot shape `i` and `other` more than `margin` apart (a pair
    /// without a fast path of its own, where one side is a hull): then parry is not asked.
    fn bounds_apart(&self, data: &mut CollisionData, i: usize, other: Other, margin: f64) -> bool {
        let other_bound = match other {
            Other::Env(_) => false,
            Other::Robot(j) => self.robot[j].bound.is_some(),
        };
        if self.robot[i].bound.is_none() && !other_bound {
            return false;
        }
        let a = self.placed_or_bound(data, i, other);
        let b = match other {
            Other::Env(k) => self.env[k].placed,
            Other::Robot(j) => self.placed_or_bound(data, j, Other::Robot(i)),
        };
        narrow::core(&a, &b).is_some_and(|c| {
            let reach = c.radius + margin;
            c.dist2 > reach * reach
        })
    }

    /// Whether robot shape `i` and `other` intersect: the exact f64 fast path when one
    /// exists, parry otherwise (unless a hull's [`Bound`] already misses).
    fn pair_intersects(&self, data: &mut CollisionData, i: usize, other: Other) -> bool {
        match self.pair_core(data, i, other) {
            Some(c) => c.intersecting(),
            None => {
                if self.bounds_apart(data, i, other, 0.0) {
                    return false;
                }
                let p = self.pose(data, i);
                let (q, shape) = self.other_parry(data, other);
                intersects(&p, self.own_parry(i, other), &q, shape)
            }
        }
    }

    /// Signed distance of robot shape `i` and `other` when below `cutoff`: exact in f64 while
    /// the cores are apart, parry's contact (EPA) when they touch or have no fast path.
    fn pair_contact(
        &self,
        data: &mut CollisionData,
        i: usize,
        other: Other,
        cutoff: f64,
    ) -> Option<RawContact> {
        match self.pair_core(data, i, other) {
            Some(c) => {
                let reach = c.radius + cutoff;
                if c.dist2 >= reach * reach {
                    return None;
                }
                if let Some(contact) = separated_contact(&c, cutoff) {
                    return Some(contact);
                }
            }
            None => {
                if self.bounds_apart(data, i, other, cutoff) {
                    return None;
                }
            }
        }
        let p = self.pose(data, i);
        let (q, shape) = self.other_parry(data, other);
        contact(&p, self.own_parry(i, other), &q, shape, cutoff)
    }

    /// Visits every pair whose bounding volumes overlap when grown by `margin`: robot shape
    /// against scene body, then robot shape against robot shape, until `f` breaks.
    fn candidates<B>(
        &self,
        data: &mut CollisionData,
        margin: f64,
        mut f: impl FnMut(&Self, &mut CollisionData, usize, Other) -> ControlFlow<B>,
    ) -> ControlFlow<B> {
        for (g, group) in self.groups.iter().enumerate() {
            if !group.moving {
                continue;
            }
            let gc = data.group_centers[g];
            for start in (0..self.env.len()).step_by(LANES) {
                let mut mask = self.env_bounds.block(start, &gc, group.radius + margin);
                while mask != 0 {
                    let k = start + mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    let e = &self.env[k];
                    if let [i] = group.shapes[..] {
                        f(self, data, i, Other::Env(k))?;
                        continue;
                    }
                    for &i in &group.shapes {
                        if sphere_meets_box(&data.centers[i], self.robot[i].radius + margin, e) {
                            f(self, data, i, Other::Env(k))?;
                        }
                    }
                }
            }
        }
        for gp in &self.group_pairs {
            let r = self.groups[gp.a].radius + self.groups[gp.b].radius + margin;
            if (data.group_centers[gp.a] - data.group_centers[gp.b]).norm_squared() > r * r {
                continue;
            }
            if let [(i, j)] = self.self_pairs[gp.pairs.clone()]
                && self.groups[gp.a].shapes.len() == 1
                && self.groups[gp.b].shapes.len() == 1
            {
                // Two lone shapes: the group test was theirs.
                f(self, data, i, Other::Robot(j))?;
                continue;
            }
            for &(i, j) in &self.self_pairs[gp.pairs.clone()] {
                let r = self.robot[i].radius + self.robot[j].radius + margin;
                if (data.centers[i] - data.centers[j]).norm_squared() <= r * r {
                    f(self, data, i, Other::Robot(j))?;
                }
            }
        }
        ControlFlow::Continue(())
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
        let hit = self.candidates(data, 0.0, |this, data, i, other| {
            if this.pair_intersects(data, i, other) {
                let b = match other {
                    Other::Env(k) => Body::Scene(k),
                    Other::Robot(j) => this.robot[j].body,
                };
                ControlFlow::Break((this.robot[i].body, b))
            } else {
                ControlFlow::Continue(())
            }
        });
        Ok(match hit {
            ControlFlow::Break(pair) => Some(pair),
            ControlFlow::Continue(()) => None,
        })
    }

    /// Every robot/scene and robot/robot pair whose signed distance is below `cutoff`, with
    /// witness points and normal, written into `out` (cleared first; its capacity is reused).
    /// Pairs are per shape, so one link may appear several times.
    pub fn proximities(
        &self,
        data: &mut CollisionData,
        q: &[f64],
        cutoff: f64,
        out: &mut Vec<Proximity>,
    ) -> Result<(), CollisionError> {
        self.proximities_impl(data, q, cutoff, out, false)
    }

    /// [`CollisionChecker::proximities`] plus, for every robot capsule, the witness pairs of
    /// its two end spheres when they are within `cutoff` too: what the differential-IK QP
    /// turns into velocity-damper constraints. A capsule lying along a face has a kink in its
    /// distance function (either end may become the closest point); one witness pair would
    /// linearise only one side of it and let the other end approach unconstrained.
    pub fn constraint_proximities(
        &self,
        data: &mut CollisionData,
        q: &[f64],
        cutoff: f64,
        out: &mut Vec<Proximity>,
    ) -> Result<(), CollisionError> {
        self.proximities_impl(data, q, cutoff, out, true)
    }

    fn proximities_impl(
        &self,
        data: &mut CollisionData,
        q: &[f64],
        cutoff: f64,
        out: &mut Vec<Proximity>,
        ends: bool,
    ) -> Result<(), CollisionError> {
        self.update(data, q)?;
        out.clear();
        let _ = self.candidates::<()>(data, cutoff, |this, data, i, other| {
            let Some(c) = this.pair_contact(data, i, other, cutoff) else {
                return ControlFlow::Continue(());
            };
            let a = this.robot[i].body;
            let b = match other {
                Other::Env(k) => Body::Scene(k),
                Other::Robot(j) => this.robot[j].body,
            };
            let main_point = c.point_a;
            out.push(c.with_bodies(a, b));
            if ends
                && let Placed::Swept { p, q, radius } = data.placed[i]
                && (q - p).norm_squared() > 0.0
            {
                let target = match other {
                    Other::Env(k) => this.env[k].placed,
                    Other::Robot(j) => data.placed[j],
                };
                for e in [p, q] {
                    let end = Placed::Swept { p: e, q: e, radius };
                    if let Some(core) = narrow::core(&end, &target)
                        && let Some(c) = separated_contact(&core, cutoff)
                        && (c.point_a - main_point).norm() > 1e-6
                    {
                        out.push(c.with_bodies(a, b));
                    }
                }
            }
            ControlFlow::Continue(())
        });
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
    /// configurations chosen so that **no point of the robot moves more than `resolution`
    /// between two consecutive checks**.
    ///
    /// The step from each checked configuration `q(t)` is sized from its actual geometry: a
    /// point `p` of a body moves at speed `≤ Σ_i |Δq_i| d_i(p)` along the segment, where
    /// `d_i(p)` is its distance from joint `i`'s axis (1 for prismatic joints); `d_i` is
    /// measured at `q(t)` (bounding sphere of the body) and can grow at most at
    /// `Σ_{k below i} |Δq_k| ρ_k` (the static lever bounds of
    /// [`CollisionChecker::displacement_bound`]), so over a step `h` every point moves at most
    /// `α h + β h²` with `α = Σ_i |Δq_i| d_i(q(t))` and `β = ½ Σ_i |Δq_i| Σ_{k below i} |Δq_k| ρ_k`;
    /// `h` solves `α h + β h² = resolution`. This takes about half the checks of stepping by
    /// the static bound alone.
    ///
    /// With the Panda's shapes inflated by its 1 cm safety margin and a resolution of at most
    /// 1 cm, the true (uninflated) arm therefore never touches an obstacle between the checks;
    /// the finger boxes carry no margin, so for them the guarantee is penetration ≤
    /// `resolution / 2`. Returns `None` when the motion is valid, else `Some(t)`: the
    /// interpolation parameter `t ∈ [0, 1]` of the first colliding configuration checked.
    pub fn first_collision_on_motion(
        &self,
        data: &mut CollisionData,
        q0: &[f64],
        q1: &[f64],
        resolution: f64,
    ) -> Result<Option<f64>, CollisionError> {
        let mut hit = None;
        self.walk_motion(data, q0, q1, resolution, |t, collides| {
            if collides {
                hit = Some(t);
                false
            } else {
                true
            }
        })?;
        Ok(hit)
    }

    /// The interpolation parameters a motion check of `q0 → q1` visits when nothing collides
    /// (for inspection and tests of the step rule; see
    /// [`CollisionChecker::first_collision_on_motion`]).
    pub fn motion_check_points(
        &self,
        data: &mut CollisionData,
        q0: &[f64],
        q1: &[f64],
        resolution: f64,
    ) -> Result<Vec<f64>, CollisionError> {
        let mut ts = Vec::new();
        self.walk_motion(data, q0, q1, resolution, |t, _| {
            ts.push(t);
            true
        })?;
        Ok(ts)
    }

    /// Walks the adaptive check points of a straight motion, calling `visit(t, collides)`
    /// until it returns `false` or `t = 1` was visited.
    fn walk_motion(
        &self,
        data: &mut CollisionData,
        q0: &[f64],
        q1: &[f64],
        resolution: f64,
        mut visit: impl FnMut(f64, bool) -> bool,
    ) -> Result<(), CollisionError> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(CollisionError::Resolution(resolution));
        }
        let nq = self.model.nq();
        if q0.len() != nq || q1.len() != nq {
            return Err(CollisionError::Kinematics(
                KinematicsError::WrongDimension {
                    expected: nq,
                    got: if q0.len() != nq { q0.len() } else { q1.len() },
                },
            ));
        }
        let mut q = std::mem::take(&mut data.interp);
        q.resize(nq, 0.0);
        // Per group, constant along the segment: β, and the smallest step the group can force
        // (with every axis distance at its static bound). Groups are visited in the order of
        // that floor; once it exceeds the step found so far, no later group can shrink it.
        data.betas.clear();
        data.alpha_max.clear();
        data.floor_steps.clear();
        for g in &self.groups {
            let mut beta = 0.0;
            let mut alpha_max = 0.0;
            // Walking leaf to root, `below` is Σ_{k below} δ_k ρ_k.
            let mut below = 0.0;
            for ja in g.chain.iter().rev() {
                let delta = ja.gain * (q1[ja.dof] - q0[ja.dof]).abs();
                if !ja.prismatic {
                    beta += 0.5 * delta * below;
                }
                alpha_max += delta * ja.lever;
                below += delta * ja.lever;
            }
            data.betas.push(beta);
            data.alpha_max.push(if g.moving { alpha_max } else { 0.0 });
            data.floor_steps.push(if g.moving {
                step_for(alpha_max, beta, resolution)
            } else {
                f64::INFINITY
            });
        }
        data.order.clear();
        data.order.extend(0..self.groups.len());
        {
            let floors = &data.floor_steps;
            data.order.sort_by(|a, b| floors[*a].total_cmp(&floors[*b]));
        }
        // α_g bounds Σ_i δ_i d_i at the current configuration. It is measured from the
        // geometry every `GEOMETRY_EVERY` checks; in between it is advanced by its own bound on
        // growth (dα/dt ≤ 2β), which stays sound and saves the axis distances.
        const GEOMETRY_EVERY: usize = 4;
        data.alphas.clear();
        data.alphas.extend_from_slice(&data.alpha_max);
        let mut t = 0.0f64;
        let mut k = 0usize;
        let result = loop {
            for (i, v) in q.iter_mut().enumerate() {
                *v = q0[i] + t * (q1[i] - q0[i]);
            }
            let collides = self.in_collision(data, &q)?;
            if !visit(t, collides) || t >= 1.0 {
                break Ok(());
            }
            if k.is_multiple_of(GEOMETRY_EVERY) {
                data.axes.clear();
                for (child, axis) in &self.axis_joints {
                    let x = data.kin.pose(*child);
                    data.axes.push((x.rotation * axis, x.translation.vector));
                }
                // Groups whose smallest possible step exceeds the step found so far keep
                // their static bound.
                let mut step = f64::INFINITY;
                for idx in 0..data.order.len() {
                    let g = data.order[idx];
                    data.alphas[g] = data.alpha_max[g];
                    if data.floor_steps[g] >= step {
                        continue;
                    }
                    let group = &self.groups[g];
                    let c = data.group_centers[g];
                    let mut alpha = 0.0;
                    for j in &group.chain {
                        let delta = j.gain * (q1[j.dof] - q0[j.dof]).abs();
                        if delta == 0.0 {
                            continue;
                        }
                        if j.prismatic {
                            alpha += delta;
                        } else {
                            let (axis, origin) = &data.axes[j.slot];
                            let r = (c - origin).cross(axis).norm() + group.radius;
                            alpha += delta * r.min(j.lever);
                        }
                    }
                    data.alphas[g] = alpha;
                    step = step.min(step_for(alpha, data.betas[g], resolution));
                }
            }
            k += 1;
            let mut step = f64::INFINITY;
            for g in 0..self.groups.len() {
                if self.groups[g].moving {
                    step = step.min(step_for(data.alphas[g], data.betas[g], resolution));
                }
            }
            // Advance every α to a bound valid at the next configuration.
            if step.is_finite() {
                for g in 0..self.groups.len() {
                    data.alphas[g] =
                        (data.alphas[g] + 2.0 * data.betas[g] * step).min(data.alpha_max[g]);
                }
            }
            t = if step.is_finite() {
                (t + step).min(1.0)
            } else {
                1.0
            };
        };
        data.interp = q;
        result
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

/// The exact contact of two fast-path shapes whose cores are apart (`None` when the cores
/// touch, where only parry's EPA gives a penetration direction, or when farther than `cutoff`).
fn separated_contact(c: &narrow::Core, cutoff: f64) -> Option<RawContact> {
    let reach = c.radius + cutoff;
    if c.dist2 >= reach * reach {
        return None;
    }
    let d = c.dist2.sqrt();
    if d <= 1e-9 {
        return None;
    }
    let n = (c.pb - c.pa) / d;
    Some(RawContact {
        distance: d - c.radius,
        point_a: Point3::from(c.pa + n * c.ra),
        point_b: Point3::from(c.pb - n * (c.radius - c.ra)),
        normal: n,
    })
}

/// Whether a sphere meets a scene body's bounding box.
fn sphere_meets_box(c: &Vector3<f64>, r: f64, e: &EnvShape) -> bool {
    let d = (e.lo - c).sup(&Vector3::zeros()) + (c - e.hi).sup(&Vector3::zeros());
    d.norm_squared() <= r * r
}

/// The largest `h` with `α h + β h² ≤ r`.
fn step_for(alpha: f64, beta: f64, r: f64) -> f64 {
    if beta > 0.0 {
        2.0 * r / (alpha + (alpha * alpha + 4.0 * beta * r).sqrt())
    } else if alpha > 0.0 {
        r / alpha
    } else {
        f64::INFINITY
    }
}

/// The movable joints above `link`, root first, with static lever bounds from the joint to a
/// sphere (`center`, `radius`) in the link frame.
fn group_chain(
    model: &RobotModel,
    link: LinkId,
    center: Vector3<f64>,
    radius: f64,
    axis_joints: &mut Vec<(LinkId, Vector3<f64>)>,
) -> Vec<ChainJoint> {
    let origin = IsometryMatrix3::from_parts(
        nalgebra::Translation3::from(center),
        nalgebra::Rotation3::identity(),
    );
    let levers = lever_arms(model, link, &origin, radius);
    let mut out = Vec::new();
    let mut cur = link;
    while let Some(jid) = model.link(cur).parent_joint {
        let j = model.joint(jid);
        let dof = j
            .dof
            .or_else(|| j.mimic.and_then(|m| model.joint(m.joint).dof));
        if let (Some(d), true) = (dof, j.kind.is_movable()) {
            let gain = j.mimic.map_or(1.0, |m| m.multiplier.abs());
            let prismatic = j.kind == astra_robots::JointKind::Prismatic;
            // `lever_arms` sums per configuration index; a joint's own share is its lever
            // divided by its gain (mimic joints of one index on one path are rare; the sum is
            // an upper bound either way).
            let lever = if prismatic {
                1.0
            } else {
                levers[d] / gain.max(1e-12)
            };
            let slot = match axis_joints.iter().position(|(c, _)| *c == j.child) {
                Some(k) => k,
                None => {
                    axis_joints.push((j.child, j.axis.into_inner()));
                    axis_joints.len() - 1
                }
            };
            out.push(ChainJoint {
                dof: d,
                slot,
                gain,
                prismatic,
                lever,
            });
        }
        cur = j.parent;
    }
    out.reverse();
    out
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
