//! The immutable robot model: links (frames), joints, limits, inertials, geometry, named
//! configurations and the allowed-collision pairs.
//!
//! A model is built once (from a URDF with [`RobotModel::from_urdf_file`] or
//! [`RobotModel::from_urdf_str`], or the built-in [`crate::panda`]) and never changes; mutable
//! per-query state lives in [`crate::KinematicsData`] (Pinocchio's Model/Data split).

use std::collections::HashMap;

use nalgebra::{IsometryMatrix3, Matrix3, Rotation3, Unit, Vector3};
use parry3d::shape::SharedShape;

use crate::error::LookupError;
use crate::geometry::Geometry;

/// Index of a link (a frame) in a [`RobotModel`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct LinkId(pub usize);

/// Index of a joint in a [`RobotModel`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JointId(pub usize);

/// The joint types the model supports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, within position limits.
    Revolute,
    /// Rotation about the axis without position limits.
    Continuous,
    /// Translation along the axis.
    Prismatic,
    /// No motion.
    Fixed,
}

impl JointKind {
    /// The URDF name of the type.
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
            JointKind::Fixed => "fixed",
        }
    }

    /// Whether the joint moves.
    pub fn is_movable(self) -> bool {
        !matches!(self, JointKind::Fixed)
    }
}

/// Limits of a movable joint, in rad (revolute, continuous) or m (prismatic) and their time
/// derivatives. Continuous joints have infinite position limits. Acceleration and jerk come from
/// the sidecar (URDF has no field for them) and are `None` when unknown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position limit.
    pub lower: f64,
    /// Upper position limit.
    pub upper: f64,
    /// Maximum speed (absolute value).
    pub velocity: f64,
    /// Maximum effort: N·m or N.
    pub effort: f64,
    /// Maximum acceleration, when known.
    pub acceleration: Option<f64>,
    /// Maximum jerk, when known.
    pub jerk: Option<f64>,
}

impl JointLimits {
    /// `value` clamped into `[lower, upper]`.
    pub fn clamp(&self, value: f64) -> f64 {
        value.clamp(self.lower, self.upper)
    }

    /// Whether `value` lies within the position limits.
    pub fn contains(&self, value: f64) -> bool {
        value >= self.lower && value <= self.upper
    }
}

/// A joint that copies another: `q = multiplier · q_target + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mimic {
    /// The joint copied (always an independent joint).
    pub joint: JointId,
    /// Gain.
    pub multiplier: f64,
    /// Offset.
    pub offset: f64,
}

/// A joint of the kinematic tree.
#[derive(Debug, Clone)]
pub struct Joint {
    /// Name, unique in the model.
    pub name: String,
    /// Type.
    pub kind: JointKind,
    /// The parent link.
    pub parent: LinkId,
    /// The child link.
    pub child: LinkId,
    /// `X_PJ`: the joint frame in the parent link's frame (the URDF `<origin>`). The child
    /// link's frame is the joint frame moved by the joint's motion.
    pub origin: IsometryMatrix3<f64>,
    /// Unit axis of motion in the joint frame (irrelevant for fixed joints).
    pub axis: Unit<Vector3<f64>>,
    /// Limits of a movable joint; `None` for fixed joints.
    pub limits: Option<JointLimits>,
    /// Set when the joint copies another.
    pub mimic: Option<Mimic>,
    /// Index in the configuration vector of an independent movable joint.
    pub dof: Option<usize>,
    /// Viscous damping from `<dynamics>` (N·m·s/rad or N·s/m), 0 when absent.
    pub damping: f64,
    /// Coulomb friction from `<dynamics>`, 0 when absent.
    pub friction: f64,
}

/// Mass properties of a link (URDF `<inertial>`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertial {
    /// Mass (kg).
    pub mass: f64,
    /// `X_LC`: the centre-of-mass frame in the link frame.
    pub origin: IsometryMatrix3<f64>,
    /// Inertia about the centre of mass in the `origin` frame's axes (kg·m²).
    pub inertia: Matrix3<f64>,
}

/// A link, which is also a frame.
#[derive(Debug, Clone)]
pub struct Link {
    /// Name, unique in the model.
    pub name: String,
    /// The joint whose child this link is; `None` for the root.
    pub parent_joint: Option<JointId>,
    /// Joints whose parent this link is.
    pub child_joints: Vec<JointId>,
    /// Mass properties, when given.
    pub inertial: Option<Inertial>,
}

/// A collision shape attached to a link.
#[derive(Debug, Clone)]
pub struct CollisionShape {
    /// Name from the URDF, when given.
    pub name: Option<String>,
    /// The link it moves with.
    pub link: LinkId,
    /// `X_LG`: the shape frame in the link frame.
    pub origin: IsometryMatrix3<f64>,
    /// The shape.
    pub geometry: Geometry,
    /// The same shape for parry3d (f32).
    pub shape: SharedShape,
}

/// A visual element of a link. Meshes that could not be read have `geometry: None`.
#[derive(Debug, Clone)]
pub struct VisualShape {
    /// The link it moves with.
    pub link: LinkId,
    /// `X_LG`.
    pub origin: IsometryMatrix3<f64>,
    /// The shape, or `None` when it was a mesh that could not be read (a warning says why).
    pub geometry: Option<Geometry>,
    /// RGBA colour from the material, when given.
    pub rgba: Option<[f64; 4]>,
}

/// One step of a precompiled chain from the root to a link: move by `pre` (the fused fixed
/// transforms since the previous movable joint, the joint origin, and a rotation taking local z
/// onto the joint axis), then by the joint's motion about (or along) local z.
#[derive(Debug, Clone)]
pub(crate) struct ChainStep {
    pub pre: IsometryMatrix3<f64>,
    pub prismatic: bool,
    pub dof: usize,
    pub multiplier: f64,
    pub offset: f64,
}

/// The precompiled path from the root to one link.
#[derive(Debug, Clone)]
pub(crate) struct FramePath {
    pub steps: Vec<ChainStep>,
    pub tail: IsometryMatrix3<f64>,
}

/// Per joint, the factorisation used by full forward kinematics:
/// `X_PC = pre · M_z(q) · post` with `post = R_a⁻¹`.
#[derive(Debug, Clone)]
pub(crate) struct JointFactor {
    pub pre: IsometryMatrix3<f64>,
    pub post: Option<Rotation3<f64>>,
}

/// A serial chain between two frames: the movable joints from `base` down to `tip`.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// The base frame.
    pub base: LinkId,
    /// The tip frame.
    pub tip: LinkId,
    /// Every joint on the path, base to tip (fixed ones included).
    pub joints: Vec<JointId>,
    /// Configuration indices of the independent joints that move the tip relative to the base
    /// (mimic joints contribute to the index they copy), in path order without repeats.
    pub dofs: Vec<usize>,
}

/// An immutable robot description.
#[derive(Debug, Clone)]
pub struct RobotModel {
    pub(crate) name: String,
    pub(crate) source: String,
    pub(crate) links: Vec<Link>,
    pub(crate) joints: Vec<Joint>,
    pub(crate) link_by_name: HashMap<String, LinkId>,
    pub(crate) joint_by_name: HashMap<String, JointId>,
    pub(crate) root: LinkId,
    /// Joints in topological order (every parent before its children).
    pub(crate) topo: Vec<JointId>,
    /// Independent movable joints, in configuration order (URDF order).
    pub(crate) dofs: Vec<JointId>,
    pub(crate) factors: Vec<JointFactor>,
    pub(crate) paths: Vec<FramePath>,
    pub(crate) max_steps: usize,
    pub(crate) collisions: Vec<CollisionShape>,
    pub(crate) visuals: Vec<VisualShape>,
    pub(crate) configurations: Vec<(String, Vec<f64>)>,
    pub(crate) base: Option<LinkId>,
    pub(crate) tcp: Option<LinkId>,
    pub(crate) allowed_pairs: Vec<(LinkId, LinkId)>,
    pub(crate) safety_margin: f64,
    /// The sidecar's `[gripper]`: the hand link and its finger links.
    pub(crate) gripper: Option<(LinkId, Vec<LinkId>)>,
    pub(crate) warnings: Vec<String>,
}

impl RobotModel {
    /// The robot's name (URDF `<robot name>`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Where the model came from: a file path, `<string>` or `built-in panda`.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// All links, indexed by [`LinkId`].
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// All joints, indexed by [`JointId`], in URDF order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// A link by id.
    pub fn link(&self, id: LinkId) -> &Link {
        &self.links[id.0]
    }

    /// A joint by id.
    pub fn joint(&self, id: JointId) -> &Joint {
        &self.joints[id.0]
    }

    /// The root link (the fixed base of the tree).
    pub fn root(&self) -> LinkId {
        self.root
    }

    /// Number of independent movable joints: the length of a configuration vector.
    pub fn nq(&self) -> usize {
        self.dofs.len()
    }

    /// The independent movable joints in configuration order.
    pub fn dof_joints(&self) -> &[JointId] {
        &self.dofs
    }

    /// Names of the independent movable joints in configuration order.
    pub fn dof_names(&self) -> Vec<&str> {
        self.dofs
            .iter()
            .map(|j| self.joints[j.0].name.as_str())
            .collect()
    }

    /// Limits of configuration entry `i`.
    ///
    /// # Panics
    /// If `i >= self.nq()`.
    pub fn dof_limits(&self, i: usize) -> &JointLimits {
        // Independent joints are movable, and movable joints always carry limits.
        self.joints[self.dofs[i].0]
            .limits
            .as_ref()
            .expect("movable joints have limits")
    }

    /// Lower and upper position limits of every configuration entry.
    pub fn position_limits(&self) -> (Vec<f64>, Vec<f64>) {
        (0..self.nq())
            .map(|i| {
                let l = self.dof_limits(i);
                (l.lower, l.upper)
            })
            .unzip()
    }

    /// Looks a link (frame) up by name.
    ///
    /// ```
    /// let panda = astra_robots::panda();
    /// let tcp = panda.link_id("panda_hand_tcp").unwrap();
    /// assert_eq!(panda.link(tcp).name, "panda_hand_tcp");
    /// assert!(panda.link_id("no_such_frame").is_err());
    /// ```
    pub fn link_id(&self, name: &str) -> Result<LinkId, LookupError> {
        self.link_by_name
            .get(name)
            .copied()
            .ok_or_else(|| LookupError::UnknownFrame {
                name: name.to_string(),
                known: self
                    .links
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Looks a joint up by name.
    pub fn joint_id(&self, name: &str) -> Result<JointId, LookupError> {
        self.joint_by_name
            .get(name)
            .copied()
            .ok_or_else(|| LookupError::UnknownJoint {
                name: name.to_string(),
            })
    }

    /// Collision shapes of all links.
    pub fn collision_shapes(&self) -> &[CollisionShape] {
        &self.collisions
    }

    /// The same robot with its collision shapes grown by `by` metres (shrunk where it is
    /// negative): capsule, sphere and rounded-mesh radii plus `by`, box extents plus `2·by`,
    /// each kept at least 0.1 mm; cylinders, plain hulls and compounds as they are. What a check
    /// at a finite resolution needs (a motion checked where no point moves more than `2d`
    /// between checks keeps the shapes grown by `-d` clear everywhere in between), and a
    /// way to try another margin.
    ///
    /// ```
    /// let panda = astra_robots::panda();
    /// let thin = panda.grown(-0.0025);
    /// let r = |m: &astra_robots::RobotModel| match m.collision_shapes()[1].geometry {
    ///     astra_robots::Geometry::Capsule { radius, .. } => radius,
    ///     _ => unreachable!(),
    /// };
    /// assert!((r(&panda) - r(&thin) - 0.0025).abs() < 1e-12);
    /// ```
    pub fn grown(&self, by: f64) -> RobotModel {
        const MIN: f64 = 1e-4;
        let mut out = self.clone();
        for c in &mut out.collisions {
            let g = match &c.geometry {
                Geometry::Capsule { radius, length } => Geometry::Capsule {
                    radius: (radius + by).max(MIN),
                    length: *length,
                },
                Geometry::Sphere { radius } => Geometry::Sphere {
                    radius: (radius + by).max(MIN),
                },
                Geometry::RoundedMesh {
                    source,
                    points,
                    radius,
                } => Geometry::RoundedMesh {
                    source: source.clone(),
                    points: points.clone(),
                    radius: (radius + by).max(MIN),
                },
                Geometry::Box { size } => Geometry::Box {
                    size: size.map(|e| (e + 2.0 * by).max(MIN)),
                },
                _ => continue,
            };
            if let Some(shape) = g.to_parry() {
                c.geometry = g;
                c.shape = shape;
            }
        }
        out
    }

    /// Visual shapes of all links.
    pub fn visual_shapes(&self) -> &[VisualShape] {
        &self.visuals
    }

    /// Named configurations (full length, in configuration order).
    pub fn configurations(&self) -> &[(String, Vec<f64>)] {
        &self.configurations
    }

    /// A named configuration, full length.
    pub fn configuration(&self, name: &str) -> Option<&[f64]> {
        self.configurations
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, q)| q.as_slice())
    }

    /// The base frame from the sidecar, else the root.
    pub fn base(&self) -> LinkId {
        self.base.unwrap_or(self.root)
    }

    /// The tool centre point frame from the sidecar, when given.
    pub fn tcp(&self) -> Option<LinkId> {
        self.tcp
    }

    /// The hand link from the sidecar's `[gripper]` (what a grasped object is attached to),
    /// when given.
    ///
    /// ```
    /// let panda = astra_robots::panda();
    /// let hand = panda.hand().expect("the Panda's sidecar names its hand");
    /// assert_eq!(panda.link(hand).name, "panda_hand");
    /// let fingers: Vec<&str> = panda.fingers().iter().map(|&f| panda.link(f).name.as_str()).collect();
    /// assert_eq!(fingers, ["panda_leftfinger", "panda_rightfinger"]);
    /// ```
    pub fn hand(&self) -> Option<LinkId> {
        self.gripper.as_ref().map(|(h, _)| *h)
    }

    /// The finger links from the sidecar's `[gripper]` (empty when it names none).
    pub fn fingers(&self) -> &[LinkId] {
        self.gripper.as_ref().map_or(&[], |(_, f)| f.as_slice())
    }

    /// Link pairs whose collisions are ignored (each pair ordered `(a, b)` with `a < b`).
    pub fn allowed_collision_pairs(&self) -> &[(LinkId, LinkId)] {
        &self.allowed_pairs
    }

    /// Whether collisions between `a` and `b` are ignored (always true for `a == b`).
    pub fn is_collision_allowed(&self, a: LinkId, b: LinkId) -> bool {
        let key = if a <= b { (a, b) } else { (b, a) };
        a == b || self.allowed_pairs.binary_search(&key).is_ok()
    }

    /// The safety margin (m) by which the collision shapes exceed the robot's true geometry,
    /// from the sidecar; 0 when not given. By convention it is carried by the rounded shapes
    /// (capsules and spheres, whose radii include it); boxes, cylinders and meshes are taken
    /// as the true geometry (the simulator shrinks only the rounded ones,
    /// `astra_physics::SimOptions::robot_without_margin`).
    pub fn safety_margin(&self) -> f64 {
        self.safety_margin
    }

    /// Warnings from loading (skipped visual meshes and the like).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The configuration with every joint at 0 clamped into its limits.
    pub fn neutral_configuration(&self) -> Vec<f64> {
        (0..self.nq())
            .map(|i| self.dof_limits(i).clamp(0.0))
            .collect()
    }

    /// The value of every joint (mimic joints included; 0 for fixed ones) for configuration `q`.
    pub fn joint_value(&self, joint: JointId, q: &[f64]) -> f64 {
        let j = &self.joints[joint.0];
        match (j.dof, j.mimic) {
            (Some(i), _) => q[i],
            (None, Some(m)) => {
                let src = self.joints[m.joint.0].dof.unwrap_or(0);
                m.multiplier * q[src] + m.offset
            }
            _ => 0.0,
        }
    }

    /// Parses a configuration: comma-separated numbers (for the first joints in configuration
    /// order; trailing joints left out take 0 clamped into their limits) or the name of a
    /// named configuration. Values are not clamped (kinematics is defined outside the limits);
    /// use [`RobotModel::limit_violations`] to check them.
    ///
    /// ```
    /// let panda = astra_robots::panda();
    /// let q = panda.parse_configuration("ready").unwrap();
    /// assert_eq!(q.len(), panda.nq());
    /// let q = panda.parse_configuration("0, -0.5, 0, -2, 0, 1.5, 0.8").unwrap();
    /// assert_eq!(q[7], 0.0); // the finger, left out, stays closed
    /// assert!(panda.parse_configuration("0, nan").is_err());
    /// assert_eq!(panda.parse_configuration("[0, -0.5]").unwrap()[1], -0.5); // a JSON array
    /// assert!(panda.parse_configuration("[[0, -0.5]]").is_err());
    /// assert_eq!(panda.parse_configuration("[]").unwrap(), panda.neutral_configuration());
    /// ```
    pub fn parse_configuration(&self, input: &str) -> Result<Vec<f64>, LookupError> {
        let trimmed = input.trim();
        if let Some(q) = self.configuration(trimmed) {
            return Ok(q.to_vec());
        }
        let err = |reason: String| LookupError::InvalidConfiguration {
            input: input.to_string(),
            reason,
        };
        if trimmed.is_empty() {
            return Err(err("empty".into()));
        }
        // A list, bare or in one pair of brackets (a JSON array of numbers).
        let list = match (trimmed.strip_prefix('['), trimmed.ends_with(']')) {
            (Some(inner), true) => &inner[..inner.len() - 1],
            (None, false) => trimmed,
            _ => return Err(err("unbalanced brackets".into())),
        };
        // `[]`: no value given (the neutral configuration, as for a JSON array of none).
        if list.trim().is_empty() && trimmed.starts_with('[') {
            return self.complete_configuration(&[]).map_err(err);
        }
        let parts: Vec<&str> = list.split(',').collect();
        let mut values = Vec::with_capacity(parts.len());
        for (i, part) in parts.iter().enumerate() {
            let v: f64 = part.trim().parse().map_err(|_| {
                if parts.len() == 1 {
                    err(format!(
                        "neither a named configuration (known: {}) nor a list of numbers",
                        self.known_configuration_names()
                    ))
                } else {
                    err(format!(
                        "value {} (`{}`) is not a number",
                        i + 1,
                        part.trim()
                    ))
                }
            })?;
            if !v.is_finite() {
                return Err(err(format!("value {} is not finite", i + 1)));
            }
            values.push(v);
        }
        self.complete_configuration(&values).map_err(err)
    }

    /// Extends a prefix of a configuration to full length (trailing joints at 0 clamped into
    /// their limits). Fails when the prefix is longer than the model's configuration.
    pub fn complete_configuration(&self, prefix: &[f64]) -> Result<Vec<f64>, String> {
        if prefix.len() > self.nq() {
            return Err(format!(
                "{} values given, the model has {} independent joints ({})",
                prefix.len(),
                self.nq(),
                self.dof_names().join(", ")
            ));
        }
        let mut q = self.neutral_configuration();
        q[..prefix.len()].copy_from_slice(prefix);
        Ok(q)
    }

    fn known_configuration_names(&self) -> String {
        if self.configurations.is_empty() {
            "none".into()
        } else {
            self.configurations
                .iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        }
    }

    /// Joints of `q` outside their position limits: `(configuration index, value)`.
    pub fn limit_violations(&self, q: &[f64]) -> Vec<(usize, f64)> {
        q.iter()
            .enumerate()
            .filter(|(i, v)| *i < self.nq() && !self.dof_limits(*i).contains(**v))
            .map(|(i, v)| (i, *v))
            .collect()
    }

    /// The serial chain from `base` down to `tip`.
    ///
    /// ```
    /// let panda = astra_robots::panda();
    /// let chain = panda.chain("panda_link0", "panda_hand_tcp").unwrap();
    /// assert_eq!(chain.dofs, vec![0, 1, 2, 3, 4, 5, 6]);
    /// assert!(panda.chain("panda_hand", "panda_link0").is_err());
    /// ```
    pub fn chain(&self, base: &str, tip: &str) -> Result<Chain, LookupError> {
        let b = self.link_id(base)?;
        let t = self.link_id(tip)?;
        let mut joints = Vec::new();
        let mut cur = t;
        while cur != b {
            match self.links[cur.0].parent_joint {
                Some(j) => {
                    joints.push(j);
                    cur = self.joints[j.0].parent;
                }
                None => {
                    return Err(LookupError::NotAChain {
                        base: base.into(),
                        tip: tip.into(),
                    });
                }
            }
        }
        joints.reverse();
        let mut dofs = Vec::new();
        for j in &joints {
            let joint = &self.joints[j.0];
            let dof = joint
                .dof
                .or_else(|| joint.mimic.and_then(|m| self.joints[m.joint.0].dof));
            if let Some(d) = dof
                && !dofs.contains(&d)
            {
                dofs.push(d);
            }
        }
        Ok(Chain {
            base: b,
            tip: t,
            joints,
            dofs,
        })
    }

    /// Ancestors of `link` up to the root (closest first), `link` excluded.
    pub fn ancestors(&self, link: LinkId) -> Vec<LinkId> {
        let mut out = Vec::new();
        let mut cur = link;
        while let Some(j) = self.links[cur.0].parent_joint {
            cur = self.joints[j.0].parent;
            out.push(cur);
        }
        out
    }
}
