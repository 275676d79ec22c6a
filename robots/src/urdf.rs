//! Loading a URDF (and its sidecar) into a [`RobotModel`].
//!
//! The XML is read twice: once with `roxmltree`, which reports syntax errors with line and
//! column and lets every element be located for later messages, and once with `urdf-rs`, which
//! gives the typed URDF structure. Every number is checked to be finite with its position;
//! structure (names, tree, limits, axes, mimic joints, meshes) is checked while the model is
//! built.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{IsometryMatrix3, Matrix3, Rotation3, Translation3, Unit, Vector3};

use crate::error::{Location, RobotError};
use crate::geometry::{Geometry, read_mesh_vertices};
use crate::kinematics::compile;
use crate::model::{
    CollisionShape, Inertial, Joint, JointId, JointKind, JointLimits, Link, LinkId, Mimic,
    RobotModel, VisualShape,
};
use crate::sidecar::apply_sidecar;

/// Where the sidecar (acceleration and jerk limits, named configurations, TCP,
/// allowed-collision pairs) comes from.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum SidecarSource {
    /// `NAME.toml` next to `NAME.urdf` when it exists (for files); none for strings.
    #[default]
    Auto,
    /// No sidecar.
    None,
    /// This file (it must exist).
    File(PathBuf),
    /// This TOML text.
    Text(String),
}

/// Options of loading a URDF.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Folders searched for `package://NAME/...` mesh references, in order, after the URDF's
    /// own folder and its ancestors (entries of `ROS_PACKAGE_PATH` are searched last).
    pub search_paths: Vec<PathBuf>,
    /// The sidecar.
    pub sidecar: SidecarSource,
}

impl RobotModel {
    /// Loads a URDF file, with the sidecar `NAME.toml` next to it when there is one.
    ///
    /// ```no_run
    /// let model = astra_robots::RobotModel::from_urdf_file("robots/franka_panda/panda.urdf")?;
    /// println!("{} has {} joints", model.name(), model.nq());
    /// # Ok::<(), astra_robots::RobotError>(())
    /// ```
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self, RobotError> {
        Self::from_urdf_file_with(path, &LoadOptions::default())
    }

    /// Loads a URDF file with explicit options.
    pub fn from_urdf_file_with(
        path: impl AsRef<Path>,
        options: &LoadOptions,
    ) -> Result<Self, RobotError> {
        let path = path.as_ref();
        let xml = astra_fs::read_text(path).map_err(|reason| RobotError::Io {
            path: path.to_path_buf(),
            reason,
        })?;
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let sidecar = match &options.sidecar {
            SidecarSource::Auto => {
                let candidate = path.with_extension("toml");
                if candidate.is_file() {
                    Some(read_sidecar(&candidate)?)
                } else {
                    None
                }
            }
            SidecarSource::None => None,
            SidecarSource::File(p) => Some(read_sidecar(p)?),
            SidecarSource::Text(t) => Some(("<string>".to_string(), t.clone())),
        };
        load(
            &xml,
            &path.display().to_string(),
            Some(&base_dir),
            sidecar,
            &options.search_paths,
        )
    }

    /// Loads a URDF from a string. Relative and `package://` mesh paths resolve against
    /// `base_dir` (and `options.search_paths`); the sidecar is used only when
    /// `options.sidecar` names one.
    ///
    /// ```
    /// let urdf = r#"<robot name="one">
    ///   <link name="base"/><link name="tip"/>
    ///   <joint name="j" type="revolute">
    ///     <parent link="base"/><child link="tip"/><axis xyz="0 0 1"/>
    ///     <limit lower="-1" upper="1" effort="1" velocity="1"/>
    ///   </joint></robot>"#;
    /// let model = astra_robots::RobotModel::from_urdf_str(urdf, None, &Default::default())?;
    /// assert_eq!(model.nq(), 1);
    /// # Ok::<(), astra_robots::RobotError>(())
    /// ```
    pub fn from_urdf_str(
        xml: &str,
        base_dir: Option<&Path>,
        options: &LoadOptions,
    ) -> Result<Self, RobotError> {
        let sidecar = match &options.sidecar {
            SidecarSource::Auto | SidecarSource::None => None,
            SidecarSource::File(p) => Some(read_sidecar(p)?),
            SidecarSource::Text(t) => Some(("<string>".to_string(), t.clone())),
        };
        load(xml, "<string>", base_dir, sidecar, &options.search_paths)
    }
}

fn read_sidecar(path: &Path) -> Result<(String, String), RobotError> {
    let text = astra_fs::read_text(path).map_err(|reason| RobotError::Io {
        path: path.to_path_buf(),
        reason,
    })?;
    Ok((path.display().to_string(), text))
}

/// Attributes that hold numbers, by element: (attribute, expected count).
fn numeric_attributes(element: &str) -> &'static [(&'static str, usize)] {
    match element {
        "origin" => &[("xyz", 3), ("rpy", 3)],
        "axis" => &[("xyz", 3)],
        "box" => &[("size", 3)],
        "cylinder" | "capsule" => &[("radius", 1), ("length", 1)],
        "sphere" => &[("radius", 1)],
        "mesh" => &[("scale", 3)],
        "limit" => &[("lower", 1), ("upper", 1), ("effort", 1), ("velocity", 1)],
        "mass" => &[("value", 1)],
        "inertia" => &[
            ("ixx", 1),
            ("ixy", 1),
            ("ixz", 1),
            ("iyy", 1),
            ("iyz", 1),
            ("izz", 1),
        ],
        "mimic" => &[("multiplier", 1), ("offset", 1)],
        "dynamics" => &[("damping", 1), ("friction", 1)],
        "color" => &[("rgba", 4)],
        "safety_controller" => &[
            ("soft_lower_limit", 1),
            ("soft_upper_limit", 1),
            ("k_position", 1),
            ("k_velocity", 1),
        ],
        _ => &[],
    }
}

/// What the first pass learns about each link and joint element.
struct Scan {
    link_pos: HashMap<String, (u32, u32)>,
    joint_pos: HashMap<String, (u32, u32)>,
    joint_has_limit: HashMap<String, bool>,
}

fn scan(xml: &str, source: &str) -> Result<Scan, RobotError> {
    let loc = |pos: Option<(u32, u32)>| {
        Box::new(Location {
            source: source.to_string(),
            position: pos,
        })
    };
    // A file nested thousands deep overflows the stack before either XML reader can report
    // it (roxmltree 0.20: 10,000 nested elements abort the process; urdf-rs recurses through
    // its serde reader too), so the depth is measured first.
    if let Some(at) = too_deep(xml, MAX_XML_DEPTH) {
        let (line, column) = crate::error::line_column(xml, at);
        return Err(RobotError::XmlSyntax {
            location: loc(Some((line as u32, column as u32))),
            message: format!(
                "elements nested more than {MAX_XML_DEPTH} deep (a URDF needs about 5)"
            ),
        });
    }
    let doc = roxmltree::Document::parse(xml).map_err(|e| {
        let p = e.pos();
        RobotError::XmlSyntax {
            location: loc(Some((p.row, p.col))),
            message: e.to_string(),
        }
    })?;
    let pos_of = |n: roxmltree::Node| {
        let p = doc.text_pos_at(n.range().start);
        (p.row, p.col)
    };
    let root = doc.root_element();
    if root.tag_name().name() != "robot" {
        return Err(RobotError::InvalidUrdf {
            location: loc(Some(pos_of(root))),
            message: format!(
                "the root element is <{}>, expected <robot>",
                root.tag_name().name()
            ),
        });
    }
    for node in root.descendants().filter(|n| n.is_element()) {
        let element = node.tag_name().name();
        for (attr, count) in numeric_attributes(element) {
            let Some(value) = node.attribute(*attr) else {
                continue;
            };
            let bad = |reason: String| RobotError::InvalidNumber {
                location: loc(Some(pos_of(node))),
                element: element.to_string(),
                attribute: attr.to_string(),
                value: value.to_string(),
                reason,
            };
            let tokens: Vec<&str> = value.split_whitespace().collect();
            if tokens.len() != *count {
                return Err(bad(format!(
                    "expected {count} number(s), found {}",
                    tokens.len()
                )));
            }
            for t in tokens {
                let v: f64 = t
                    .parse()
                    .map_err(|_| bad(format!("`{t}` is not a number")))?;
                if v.is_nan() {
                    return Err(bad("NaN is not allowed".into()));
                }
                if v.is_infinite() {
                    return Err(bad("infinite values are not allowed".into()));
                }
            }
        }
    }
    let mut s = Scan {
        link_pos: HashMap::new(),
        joint_pos: HashMap::new(),
        joint_has_limit: HashMap::new(),
    };
    for node in root.children().filter(|n| n.is_element()) {
        let kind = node.tag_name().name();
        if kind != "link" && kind != "joint" {
            continue;
        }
        let Some(name) = node.attribute("name") else {
            return Err(RobotError::InvalidUrdf {
                location: loc(Some(pos_of(node))),
                message: format!("<{kind}> without a `name` attribute"),
            });
        };
        let table = if kind == "link" {
            &mut s.link_pos
        } else {
            &mut s.joint_pos
        };
        if table.insert(name.to_string(), pos_of(node)).is_some() {
            return Err(RobotError::DuplicateName {
                location: loc(Some(pos_of(node))),
                kind: if kind == "link" { "link" } else { "joint" },
                name: name.to_string(),
            });
        }
        if kind == "joint" {
            let ty = node.attribute("type").unwrap_or("");
            match ty {
                "revolute" | "continuous" | "prismatic" | "fixed" => {}
                "floating" | "planar" | "spherical" => {
                    return Err(RobotError::UnsupportedJoint {
                        location: loc(Some(pos_of(node))),
                        joint: name.to_string(),
                        kind: ty.to_string(),
                    });
                }
                other => {
                    return Err(RobotError::InvalidUrdf {
                        location: loc(Some(pos_of(node))),
                        message: format!("joint `{name}` has unknown type `{other}`"),
                    });
                }
            }
            for required in ["parent", "child"] {
                if !node.children().any(|c| c.has_tag_name(required)) {
                    return Err(RobotError::InvalidUrdf {
                        location: loc(Some(pos_of(node))),
                        message: format!("joint `{name}` has no <{required}> element"),
                    });
                }
            }
            let limit = node.children().find(|c| c.has_tag_name("limit"));
            if let Some(l) = limit
                && (ty == "revolute" || ty == "prismatic")
                && l.attribute("velocity").is_none()
            {
                return Err(RobotError::InvalidUrdf {
                    location: loc(Some(pos_of(l))),
                    message: format!("joint `{name}`: <limit> has no `velocity` attribute"),
                });
            }
            let has_limit = limit.is_some();
            s.joint_has_limit.insert(name.to_string(), has_limit);
        }
    }
    Ok(s)
}

fn iso(xyz: &[f64; 3], rpy: &[f64; 3]) -> IsometryMatrix3<f64> {
    IsometryMatrix3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// Resolves a mesh filename (`package://`, `file://`, relative or absolute) to candidate paths.
fn mesh_candidates(filename: &str, base_dir: Option<&Path>, search: &[PathBuf]) -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Some(b) = base_dir {
        roots.extend(b.ancestors().map(Path::to_path_buf));
    }
    roots.extend(search.iter().cloned());
    if let Some(rpp) = std::env::var_os("ROS_PACKAGE_PATH") {
        roots.extend(std::env::split_paths(&rpp));
    }
    if let Some(rest) = filename.strip_prefix("package://") {
        let (package, rel) = rest.split_once('/').unwrap_or((rest, ""));
        let mut out = Vec::new();
        for r in &roots {
            out.push(r.join(package).join(rel));
            if r.file_name().and_then(|n| n.to_str()) == Some(package) {
                out.push(r.join(rel));
            }
        }
        out
    } else {
        let path = PathBuf::from(filename.strip_prefix("file://").unwrap_or(filename));
        if path.is_absolute() {
            vec![path]
        } else {
            let mut out = vec![
                base_dir
                    .map(|b| b.join(&path))
                    .unwrap_or_else(|| path.clone()),
            ];
            out.extend(search.iter().map(|s| s.join(&path)));
            out
        }
    }
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

/// Converts a URDF geometry. `Ok(Err(message))` is a mesh problem the caller may downgrade to a
/// warning (visuals); `Err` is always an error.
fn convert_geometry(
    g: &urdf_rs::Geometry,
    link: &str,
    location: &Location,
    base_dir: Option<&Path>,
    search: &[PathBuf],
) -> Result<Result<Geometry, RobotError>, RobotError> {
    let invalid = |reason: String| RobotError::InvalidGeometry {
        location: Box::new(location.clone()),
        link: link.to_string(),
        reason,
    };
    Ok(Ok(match g {
        urdf_rs::Geometry::Box { size } => {
            if !size.iter().all(|s| positive(*s)) {
                return Err(invalid(format!("box size {:?} must be positive", size.0)));
            }
            Geometry::Box {
                size: Vector3::new(size[0], size[1], size[2]),
            }
        }
        urdf_rs::Geometry::Cylinder { radius, length } => {
            if !positive(*radius) || !positive(*length) {
                return Err(invalid(format!(
                    "cylinder radius {radius} and length {length} must be positive"
                )));
            }
            Geometry::Cylinder {
                radius: *radius,
                length: *length,
            }
        }
        urdf_rs::Geometry::Capsule { radius, length } => {
            if !(positive(*radius) && length.is_finite() && *length >= 0.0) {
                return Err(invalid(format!(
                    "capsule radius {radius} must be positive and length {length} non-negative"
                )));
            }
            Geometry::Capsule {
                radius: *radius,
                length: *length,
            }
        }
        urdf_rs::Geometry::Sphere { radius } => {
            if !positive(*radius) {
                return Err(invalid(format!("sphere radius {radius} must be positive")));
            }
            Geometry::Sphere { radius: *radius }
        }
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let scale = scale
                .map(|s| Vector3::new(s[0], s[1], s[2]))
                .unwrap_or(Vector3::repeat(1.0));
            if scale.iter().any(|s| *s == 0.0) {
                return Err(invalid(format!(
                    "mesh scale {:?} has a zero entry",
                    scale.as_slice()
                )));
            }
            let tried = mesh_candidates(filename, base_dir, search);
            let Some(path) = tried.iter().find(|p| p.is_file()).cloned() else {
                return Ok(Err(RobotError::MissingMesh {
                    location: Box::new(location.clone()),
                    link: link.to_string(),
                    filename: filename.clone(),
                    tried,
                }));
            };
            let points = match read_mesh_vertices(&path, scale) {
                Ok(p) => p,
                Err(e) => return Ok(Err(e)),
            };
            let geometry = Geometry::ConvexMesh {
                source: path.clone(),
                points,
            };
            if geometry.to_parry().is_none() {
                return Ok(Err(RobotError::InvalidMesh {
                    path,
                    reason: "its vertices are flat or degenerate: no 3D convex hull".into(),
                }));
            }
            geometry
        }
    }))
}

pub(crate) fn load(
    xml: &str,
    source: &str,
    base_dir: Option<&Path>,
    sidecar: Option<(String, String)>,
    search: &[PathBuf],
) -> Result<RobotModel, RobotError> {
    let scan = scan(xml, source)?;
    let loc_link = |name: &str| {
        Box::new(Location {
            source: source.to_string(),
            position: scan.link_pos.get(name).copied(),
        })
    };
    let loc_joint = |name: &str| {
        Box::new(Location {
            source: source.to_string(),
            position: scan.joint_pos.get(name).copied(),
        })
    };
    let robot = urdf_rs::read_from_string(xml).map_err(|e| RobotError::InvalidUrdf {
        location: Box::new(Location {
            source: source.to_string(),
            position: None,
        }),
        message: e.to_string(),
    })?;

    let mut warnings = Vec::new();
    let mut links: Vec<Link> = Vec::with_capacity(robot.links.len());
    let mut link_by_name = HashMap::new();
    for l in &robot.links {
        link_by_name.insert(l.name.clone(), LinkId(links.len()));
        let i = &l.inertial;
        let inertia = Matrix3::new(
            i.inertia.ixx,
            i.inertia.ixy,
            i.inertia.ixz,
            i.inertia.ixy,
            i.inertia.iyy,
            i.inertia.iyz,
            i.inertia.ixz,
            i.inertia.iyz,
            i.inertia.izz,
        );
        if i.mass.value < 0.0 {
            return Err(RobotError::InvalidUrdf {
                location: loc_link(&l.name),
                message: format!("link `{}` has negative mass {}", l.name, i.mass.value),
            });
        }
        let inertial = (i.mass.value > 0.0 || inertia.norm() > 0.0).then(|| Inertial {
            mass: i.mass.value,
            origin: iso(&i.origin.xyz, &i.origin.rpy),
            inertia,
        });
        links.push(Link {
            name: l.name.clone(),
            parent_joint: None,
            child_joints: Vec::new(),
            inertial,
        });
    }

    let mut joints: Vec<Joint> = Vec::with_capacity(robot.joints.len());
    let mut joint_by_name = HashMap::new();
    for j in &robot.joints {
        let location = loc_joint(&j.name);
        let find = |name: &str, role: &'static str| {
            link_by_name
                .get(name)
                .copied()
                .ok_or_else(|| RobotError::UnknownLink {
                    location: location.clone(),
                    joint: j.name.clone(),
                    role,
                    link: name.to_string(),
                })
        };
        let parent = find(&j.parent.link, "parent")?;
        let child = find(&j.child.link, "child")?;
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            ref other => {
                return Err(RobotError::UnsupportedJoint {
                    location,
                    joint: j.name.clone(),
                    kind: format!("{other:?}").to_lowercase(),
                });
            }
        };
        let raw_axis = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
        let axis = if kind.is_movable() {
            if raw_axis.norm() < 1e-9 {
                return Err(RobotError::ZeroAxis {
                    location,
                    joint: j.name.clone(),
                    axis: j.axis.xyz.0,
                });
            }
            Unit::new_normalize(raw_axis)
        } else {
            Vector3::x_axis()
        };
        let limits = match kind {
            JointKind::Fixed => None,
            JointKind::Continuous => Some(JointLimits {
                lower: f64::NEG_INFINITY,
                upper: f64::INFINITY,
                velocity: j.limit.velocity,
                effort: j.limit.effort,
                acceleration: None,
                jerk: None,
            }),
            JointKind::Revolute | JointKind::Prismatic => {
                if !scan.joint_has_limit.get(&j.name).copied().unwrap_or(false) {
                    return Err(RobotError::MissingLimit {
                        location,
                        joint: j.name.clone(),
                        kind: kind.as_str(),
                    });
                }
                if j.limit.lower > j.limit.upper {
                    return Err(RobotError::InvalidLimits {
                        location,
                        joint: j.name.clone(),
                        lower: j.limit.lower,
                        upper: j.limit.upper,
                    });
                }
                Some(JointLimits {
                    lower: j.limit.lower,
                    upper: j.limit.upper,
                    velocity: j.limit.velocity,
                    effort: j.limit.effort,
                    acceleration: None,
                    jerk: None,
                })
            }
        };
        if let Some(l) = &limits {
            for (field, value) in [("velocity", l.velocity), ("effort", l.effort)] {
                if value < 0.0 {
                    return Err(RobotError::NegativeLimit {
                        location: location.clone(),
                        joint: j.name.clone(),
                        field,
                        value,
                    });
                }
            }
        }
        if let Some(prev) = links[child.0].parent_joint {
            return Err(RobotError::MultipleParents {
                location,
                link: j.child.link.clone(),
                first: joints[prev.0].name.clone(),
                second: j.name.clone(),
            });
        }
        let id = JointId(joints.len());
        links[child.0].parent_joint = Some(id);
        links[parent.0].child_joints.push(id);
        joint_by_name.insert(j.name.clone(), id);
        joints.push(Joint {
            name: j.name.clone(),
            kind,
            parent,
            child,
            origin: iso(&j.origin.xyz, &j.origin.rpy),
            axis,
            limits,
            mimic: None,
            dof: None,
            damping: j.dynamics.as_ref().map_or(0.0, |d| d.damping),
            friction: j.dynamics.as_ref().map_or(0.0, |d| d.friction),
        });
    }

    // Mimic joints (second pass: the target may come later in the file).
    for (idx, j) in robot.joints.iter().enumerate() {
        let Some(m) = &j.mimic else { continue };
        let err = |reason: &str| RobotError::InvalidMimic {
            location: loc_joint(&j.name),
            joint: j.name.clone(),
            target: m.joint.clone(),
            reason: reason.to_string(),
        };
        if !joints[idx].kind.is_movable() {
            return Err(err("a fixed joint cannot mimic"));
        }
        let target = *joint_by_name
            .get(&m.joint)
            .ok_or_else(|| err("no such joint"))?;
        if target.0 == idx {
            return Err(err("a joint cannot mimic itself"));
        }
        if !joints[target.0].kind.is_movable() {
            return Err(err("the target is a fixed joint"));
        }
        if robot.joints[target.0].mimic.is_some() {
            return Err(err(
                "the target is itself a mimic joint (chains are not supported)",
            ));
        }
        joints[idx].mimic = Some(Mimic {
            joint: target,
            multiplier: m.multiplier.unwrap_or(1.0),
            offset: m.offset.unwrap_or(0.0),
        });
    }
    let mut dofs = Vec::new();
    for (i, j) in joints.iter_mut().enumerate() {
        if j.kind.is_movable() && j.mimic.is_none() {
            j.dof = Some(dofs.len());
            dofs.push(JointId(i));
        }
    }

    // The tree: exactly one root, every link reachable from it.
    let file_loc = Box::new(Location {
        source: source.to_string(),
        position: None,
    });
    let roots: Vec<LinkId> = (0..links.len())
        .filter(|i| links[*i].parent_joint.is_none())
        .map(LinkId)
        .collect();
    if roots.len() != 1 {
        if roots.is_empty() && !links.is_empty() {
            return Err(RobotError::Cycle {
                location: file_loc,
                links: links.iter().map(|l| l.name.clone()).collect(),
            });
        }
        return Err(RobotError::RootCount {
            location: file_loc,
            roots: roots.iter().map(|r| links[r.0].name.clone()).collect(),
        });
    }
    let root = roots[0];
    let mut topo = Vec::with_capacity(joints.len());
    let mut stack = vec![root];
    let mut reached = vec![false; links.len()];
    reached[root.0] = true;
    while let Some(l) = stack.pop() {
        for &j in links[l.0].child_joints.iter().rev() {
            topo.push(j);
            let c = joints[j.0].child;
            reached[c.0] = true;
            stack.push(c);
        }
    }
    if reached.iter().any(|r| !r) {
        return Err(RobotError::Cycle {
            location: file_loc,
            links: (0..links.len())
                .filter(|i| !reached[*i])
                .map(|i| links[i].name.clone())
                .collect(),
        });
    }

    // Geometry.
    let materials: HashMap<&str, [f64; 4]> = robot
        .materials
        .iter()
        .filter_map(|m| m.color.as_ref().map(|c| (m.name.as_str(), c.rgba.0)))
        .collect();
    let mut collisions = Vec::new();
    let mut visuals = Vec::new();
    for (li, l) in robot.links.iter().enumerate() {
        let location = loc_link(&l.name);
        for c in &l.collision {
            let geometry = convert_geometry(&c.geometry, &l.name, &location, base_dir, search)??;
            let Some(shape) = geometry.to_parry() else {
                return Err(RobotError::InvalidGeometry {
                    location: location.clone(),
                    link: l.name.clone(),
                    reason: "degenerate shape".into(),
                });
            };
            collisions.push(CollisionShape {
                name: c.name.clone(),
                link: LinkId(li),
                origin: iso(&c.origin.xyz, &c.origin.rpy),
                geometry,
                shape,
            });
        }
        for v in &l.visual {
            let geometry =
                match convert_geometry(&v.geometry, &l.name, &location, base_dir, search)? {
                    Ok(g) => Some(g),
                    Err(e) => {
                        warnings.push(format!("visual of link `{}` skipped: {e}", l.name));
                        None
                    }
                };
            let rgba = v.material.as_ref().and_then(|m| {
                m.color
                    .as_ref()
                    .map(|c| c.rgba.0)
                    .or_else(|| materials.get(m.name.as_str()).copied())
            });
            visuals.push(VisualShape {
                link: LinkId(li),
                origin: iso(&v.origin.xyz, &v.origin.rpy),
                geometry,
                rgba,
            });
        }
    }

    let mut model = RobotModel {
        name: robot.name.clone(),
        source: source.to_string(),
        links,
        joints,
        link_by_name,
        joint_by_name,
        root,
        topo,
        dofs,
        factors: Vec::new(),
        paths: Vec::new(),
        max_steps: 0,
        collisions,
        visuals,
        configurations: Vec::new(),
        base: None,
        tcp: None,
        gripper: None,
        allowed_pairs: Vec::new(),
        safety_margin: 0.0,
        warnings,
    };
    if let Some((name, text)) = sidecar {
        apply_sidecar(&mut model, &name, &text)?;
    }
    compile(&mut model);
    Ok(model)
}

/// The deepest nesting of elements a URDF may have.
pub const MAX_XML_DEPTH: usize = 64;

/// The byte offset of the first element nested deeper than `max` in `xml`, if there is one. A
/// lexical scan: comments, CDATA, processing instructions, declarations and quoted attribute
/// values are skipped; every `<name` opens an element, `/>` and `</name>` close one (malformed
/// text is left for the XML reader to report).
fn too_deep(xml: &str, max: usize) -> Option<usize> {
    let b = xml.as_bytes();
    let find = |from: usize, pat: &[u8]| {
        b.get(from..)
            .and_then(|rest| rest.windows(pat.len()).position(|w| w == pat))
            .map(|i| from + i + pat.len())
    };
    let (mut i, mut depth) = (0usize, 0usize);
    while i < b.len() {
        if b[i] != b'<' {
            i += 1;
            continue;
        }
        let rest = &b[i..];
        let skip = if rest.starts_with(b"<!--") {
            find(i + 4, b"-->")
        } else if rest.starts_with(b"<![CDATA[") {
            find(i + 9, b"]]>")
        } else if rest.starts_with(b"<?") {
            find(i + 2, b"?>")
        } else if rest.starts_with(b"<!") {
            find(i + 2, b">")
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            find(i + 2, b">")
        } else {
            // An opening tag: to its `>` outside quotes.
            let start = i;
            let mut j = i + 1;
            let mut quote: Option<u8> = None;
            let mut end = None;
            while j < b.len() {
                match (quote, b[j]) {
                    (Some(q), c) if c == q => quote = None,
                    (Some(_), _) => {}
                    (None, c @ (b'"' | b'\'')) => quote = Some(c),
                    (None, b'>') => {
                        end = Some(j);
                        break;
                    }
                    _ => {}
                }
                j += 1;
            }
            let end = end?;
            if b[end - 1] != b'/' {
                depth += 1;
                if depth > max {
                    return Some(start);
                }
            }
            Some(end + 1)
        };
        match skip {
            Some(next) => i = next,
            None => return None,
        }
    }
    None
}

#[cfg(test)]
mod depth_tests {
    use super::too_deep;

    #[test]
    fn nesting_is_measured_past_comments_quotes_and_empty_elements() {
        assert_eq!(too_deep("<a><b><c/></b></a>", 2), None);
        assert_eq!(too_deep("<a><b><c></c></b></a>", 2), Some(6));
        let deep = format!("<robot>{}", "<a>".repeat(100));
        assert_eq!(too_deep(&deep, 64), Some(7 + 63 * 3));
        // Tags inside comments, CDATA and attribute values do not nest.
        let hidden = format!(
            "<robot><!-- {0} --><![CDATA[{0}]]><link name=\"{0}\"/><?p {0}?></robot>",
            "<a>".repeat(100)
        );
        assert_eq!(too_deep(&hidden, 2), None);
        // Closing tags keep the depth down: a long flat file is fine.
        assert_eq!(too_deep(&"<a></a>".repeat(10_000), 1), None);
        assert_eq!(too_deep(crate::PANDA_URDF, 8), None);
    }
}
