//! Scenes: the fixed obstacles and movable objects around the robot, read from TOML.
//!
//! ```toml
//! [robot]                   # optional
//! start = "ready"           # a named configuration or comma-separated joint values
//!
//! [[obstacle]]              # fixed
//! name = "table"
//! shape = "box"             # box | sphere | cylinder | capsule | mesh | hull | bin | bowl | plate | compound
//! size = [1.4, 1.8, 0.04]   # box: full extents; sphere: [r]; cylinder and capsule: [r, length] along local z
//! position = [0.35, 0.0, -0.02]
//! rpy = [0.0, 0.0, 0.0]     # optional, URDF convention (Rz·Ry·Rx)
//!
//! [[object]]                # movable: simulated by the physics crate, an obstacle for planning
//! name = "red_cube"
//! shape = "box"
//! size = [0.05, 0.05, 0.05]
//! position = [0.5, 0.1, 0.025]
//! mass = 0.1                # kg, required for objects, > 0
//! color = "red"             # optional: a palette name or [r, g, b] in 0..1
//! friction = 0.8            # optional, default 0.7
//! restitution = 0.0         # optional, default 0
//! ```
//!
//! Other shapes:
//! - `shape = "mesh"`, `path = "file.stl"` (STL or OBJ, relative to the scene file; its convex
//!   hull is used) and an optional `scale = [sx, sy, sz]` instead of `size`.
//! - `shape = "hull"`, `points = [[x, y, z], ...]`: the convex hull of at least 4 points that
//!   span a volume.
//! - Containers, framed at the centre of their underside (`z = 0` stands them on a surface),
//!   with an optional `wall` thickness: `"bin"` with `size = [x, y, height]` (outer extents,
//!   open top, five boxes; wall 1 cm), `"bowl"` and `"plate"` with `size = [rim radius, height]`
//!   (a disc floor and a ring of 16 flaring slabs, see [`dish_geometry`]; wall 6 and 5 mm).
//! - `shape = "compound"`: rigidly joined parts, each a `[[object.part]]` (or
//!   `[[obstacle.part]]`) table with its own `shape`, `size`/`points`/`path`, and `position`
//!   and `rpy` in the body's frame (default: its origin). A mug:
//!
//! ```toml
//! [[object]]
//! name = "mug"
//! shape = "compound"
//! position = [0.5, 0.2, 0.0]
//! mass = 0.25
//! [[object.part]]
//! shape = "bowl"            # the cup: containers can be parts
//! size = [0.04, 0.09]
//! [[object.part]]
//! shape = "box"             # the handle
//! size = [0.03, 0.012, 0.05]
//! position = [0.055, 0.0, 0.05]
//! ```
//!
//! Lengths are metres, angles radians; positions are in the robot's base frame.
//!
//! Every error names the file, the entry (`obstacle[0] "table"`), the field and the problem.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use astra_robots::Geometry;
use astra_robots::geometry::read_mesh_vertices;
use nalgebra::{IsometryMatrix3, Rotation3, Translation3, Vector3};
use parry3d::shape::SharedShape;
use serde::Deserialize;

/// A scene-file problem, with the file, entry and field it concerns.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("cannot read scene {path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{source_name}: line {line}, column {column}: TOML syntax error: {message}")]
    Syntax {
        /// The file.
        source_name: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// An entry or top-level key is wrong.
    #[error("{source_name}: {entry}: {message}")]
    Invalid {
        /// The file.
        source_name: String,
        /// `obstacle[2] "shelf"`, `object[0]`, `robot` or `top level`.
        entry: String,
        /// What is wrong, naming the field.
        message: String,
    },
}

/// RGB colour in 0..1.
pub type Rgb = [f64; 3];

/// The named colours scene files may use.
pub const PALETTE: &[(&str, Rgb)] = &[
    ("red", [0.85, 0.12, 0.12]),
    ("green", [0.15, 0.65, 0.2]),
    ("blue", [0.15, 0.3, 0.85]),
    ("yellow", [0.95, 0.85, 0.15]),
    ("orange", [0.95, 0.5, 0.1]),
    ("purple", [0.55, 0.2, 0.7]),
    ("pink", [0.95, 0.55, 0.7]),
    ("cyan", [0.1, 0.75, 0.8]),
    ("brown", [0.5, 0.32, 0.15]),
    ("white", [0.95, 0.95, 0.95]),
    ("gray", [0.5, 0.5, 0.5]),
    ("black", [0.08, 0.08, 0.08]),
    ("wood", [0.72, 0.55, 0.36]),
];

/// Looks a palette colour up by name.
pub fn palette_color(name: &str) -> Option<Rgb> {
    PALETTE.iter().find(|(n, _)| *n == name).map(|(_, c)| *c)
}

/// A shape placed in the scene.
#[derive(Debug, Clone)]
pub struct SceneBody {
    /// Unique name within the scene.
    pub name: String,
    /// The shape in its own frame.
    pub geometry: Geometry,
    /// The same shape for parry3d.
    pub shape: SharedShape,
    /// `X_WB`: its pose in the robot's base frame.
    pub pose: IsometryMatrix3<f64>,
    /// Colour, when given.
    pub color: Option<Rgb>,
    /// Mass (kg): always set for objects, `None` for obstacles.
    pub mass: Option<f64>,
    /// Coulomb friction coefficient.
    pub friction: f64,
    /// Restitution coefficient.
    pub restitution: f64,
}

/// A scene: fixed obstacles, movable objects and the robot's start.
#[derive(Debug, Clone, Default)]
pub struct Scene {
    /// Fixed bodies.
    pub obstacles: Vec<SceneBody>,
    /// Movable bodies.
    pub objects: Vec<SceneBody>,
    /// The robot's start configuration as written (`None`: the default, `ready`).
    pub robot_start: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    robot: Option<RawRobot>,
    #[serde(default)]
    obstacle: Vec<toml::Value>,
    #[serde(default)]
    object: Vec<toml::Value>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    start: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum RawColor {
    Name(String),
    Rgb([f64; 3]),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBody {
    name: String,
    shape: String,
    size: Option<Vec<f64>>,
    path: Option<PathBuf>,
    scale: Option<[f64; 3]>,
    points: Option<Vec<[f64; 3]>>,
    wall: Option<f64>,
    position: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
    #[serde(default)]
    part: Vec<RawPart>,
    mass: Option<f64>,
    color: Option<RawColor>,
    friction: Option<f64>,
    restitution: Option<f64>,
}

/// A compound's part: a shape at a pose in the body's frame.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPart {
    shape: String,
    size: Option<Vec<f64>>,
    path: Option<PathBuf>,
    scale: Option<[f64; 3]>,
    points: Option<Vec<[f64; 3]>>,
    wall: Option<f64>,
    #[serde(default)]
    position: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
}

impl Scene {
    /// Reads a scene file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, SceneError> {
        let path = path.as_ref();
        let text = astra_fs::read_text(path).map_err(|reason| SceneError::Io {
            path: path.to_path_buf(),
            reason,
        })?;
        Self::from_toml_str(&text, &path.display().to_string(), path.parent())
    }

    /// Parses scene TOML. `source_name` appears in errors; mesh paths resolve against
    /// `base_dir`.
    ///
    /// ```
    /// let scene = astra_control::Scene::from_toml_str(r#"
    ///     [[obstacle]]
    ///     name = "table"
    ///     shape = "box"
    ///     size = [1.4, 1.8, 0.04]
    ///     position = [0.35, 0.0, -0.02]
    /// "#, "<example>", None)?;
    /// assert_eq!(scene.obstacles[0].name, "table");
    /// # Ok::<(), astra_control::SceneError>(())
    /// ```
    pub fn from_toml_str(
        text: &str,
        source_name: &str,
        base_dir: Option<&Path>,
    ) -> Result<Self, SceneError> {
        let invalid = |entry: String, message: String| SceneError::Invalid {
            source_name: source_name.to_string(),
            entry,
            message,
        };
        let raw: RawFile = toml::from_str(text).map_err(|e| {
            let (line, column) =
                astra_robots::error::line_column(text, e.span().map_or(0, |s| s.start));
            let message = e.message().trim().replace('\n', " ");
            if message.starts_with("unknown field") {
                invalid("top level".into(), message)
            } else {
                SceneError::Syntax {
                    source_name: source_name.to_string(),
                    line,
                    column,
                    message,
                }
            }
        })?;
        let mut names = HashSet::new();
        let mut scene = Scene {
            robot_start: raw.robot.and_then(|r| r.start),
            ..Scene::default()
        };
        for (kind, values) in [("obstacle", &raw.obstacle), ("object", &raw.object)] {
            for (i, value) in values.iter().enumerate() {
                let label = |name: Option<&str>| match name {
                    Some(n) => format!("{kind}[{i}] \"{n}\""),
                    None => format!("{kind}[{i}]"),
                };
                let name_hint = value
                    .get("name")
                    .and_then(|n| n.as_str())
                    .map(str::to_string);
                let body: RawBody = value.clone().try_into().map_err(|e: toml::de::Error| {
                    invalid(
                        label(name_hint.as_deref()),
                        e.message().trim().replace('\n', " "),
                    )
                })?;
                let entry = label(Some(&body.name));
                let body = convert_body(body, kind == "object", base_dir)
                    .map_err(|m| invalid(entry.clone(), m))?;
                if !names.insert(body.name.clone()) {
                    return Err(invalid(
                        entry,
                        format!("`name`: \"{}\" is used twice", body.name),
                    ));
                }
                if kind == "object" {
                    scene.objects.push(body);
                } else {
                    scene.obstacles.push(body);
                }
            }
        }
        Ok(scene)
    }

    /// Every body: obstacles, then objects.
    pub fn bodies(&self) -> impl Iterator<Item = &SceneBody> {
        self.obstacles.iter().chain(self.objects.iter())
    }

    /// A body by name.
    pub fn body(&self, name: &str) -> Option<&SceneBody> {
        self.bodies().find(|b| b.name == name)
    }
}

fn finite(field: &str, values: &[f64]) -> Result<(), String> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(format!("`{field}`: value {} is not finite", i + 1)),
        None => Ok(()),
    }
}

/// One shape's fields, from a body or a compound's part.
struct ShapeSpec<'a> {
    shape: &'a str,
    size: Option<&'a [f64]>,
    path: Option<&'a PathBuf>,
    scale: Option<[f64; 3]>,
    points: Option<&'a [[f64; 3]]>,
    wall: Option<f64>,
}

/// Both raw entries carry the same shape fields.
macro_rules! shape_spec {
    ($($t:ty),*) => {$(
        impl $t {
            fn spec(&self) -> ShapeSpec<'_> {
                ShapeSpec {
                    shape: &self.shape,
                    size: self.size.as_deref(),
                    path: self.path.as_ref(),
                    scale: self.scale,
                    points: self.points.as_deref(),
                    wall: self.wall,
                }
            }
        }
    )*};
}
shape_spec!(RawBody, RawPart);

const SHAPES: &str = "box, sphere, cylinder, capsule, mesh, hull, bin, bowl, plate or compound";

fn shape_geometry(spec: &ShapeSpec, base_dir: Option<&Path>) -> Result<Geometry, String> {
    let shape = spec.shape;
    let need = |n: usize, what: &str| -> Result<Vec<f64>, String> {
        let s = spec
            .size
            .ok_or_else(|| format!("`size` is required for a {shape} ({what})"))?;
        if s.len() != n {
            return Err(format!(
                "`size`: a {shape} needs {n} value(s) ({what}), got {}",
                s.len()
            ));
        }
        finite("size", s)?;
        if let Some(i) = s.iter().position(|v| *v <= 0.0) {
            return Err(format!(
                "`size`: value {} = {} must be positive",
                i + 1,
                s[i]
            ));
        }
        Ok(s.to_vec())
    };
    if shape != "mesh" && (spec.path.is_some() || spec.scale.is_some()) {
        return Err(format!(
            "`path` and `scale` are only for meshes, not for a {shape}"
        ));
    }
    if shape != "hull" && spec.points.is_some() {
        return Err(format!("`points` is only for hulls, not for a {shape}"));
    }
    let container = matches!(shape, "bin" | "bowl" | "plate");
    if !container && spec.wall.is_some() {
        return Err(format!(
            "`wall` is only for containers (bin, bowl, plate), not for a {shape}"
        ));
    }
    let wall = |default: f64, limit: f64, what: &str| -> Result<f64, String> {
        let w = spec.wall.unwrap_or(default);
        if !(w.is_finite() && w > 0.0 && w < limit) {
            return Err(format!(
                "`wall` = {w}: must be positive and less than {limit} ({what})"
            ));
        }
        Ok(w)
    };
    Ok(match shape {
        "box" => {
            let s = need(3, "full extents x, y, z")?;
            Geometry::Box {
                size: Vector3::new(s[0], s[1], s[2]),
            }
        }
        "sphere" => Geometry::Sphere {
            radius: need(1, "radius")?[0],
        },
        "cylinder" => {
            let s = need(2, "radius, length")?;
            Geometry::Cylinder {
                radius: s[0],
                length: s[1],
            }
        }
        "capsule" => {
            let s = need(2, "radius, length")?;
            Geometry::Capsule {
                radius: s[0],
                length: s[1],
            }
        }
        "bin" => {
            let s = need(3, "outer extents x, y and height")?;
            let min = s[0].min(s[1]).min(s[2]) / 2.0;
            bin_geometry(
                [s[0], s[1], s[2]],
                wall(0.01, min, "half the smallest extent")?,
            )
        }
        "bowl" | "plate" => {
            let s = need(2, "rim radius, height")?;
            let (default, floor) = if shape == "bowl" {
                (0.006, BOWL_FLOOR)
            } else {
                (0.005, PLATE_FLOOR)
            };
            let w = wall(
                default,
                s[1].min(s[0] * floor),
                "the height and the floor radius",
            )?;
            dish_geometry(s[0], s[1], w, floor)
        }
        "hull" => {
            if spec.size.is_some() {
                return Err("`size` is not used by hulls: give `points`".into());
            }
            let pts = spec
                .points
                .ok_or("`points` is required for a hull ([[x, y, z], ...], at least 4)")?;
            for (i, p) in pts.iter().enumerate() {
                finite(&format!("points[{i}]"), p)?;
            }
            if pts.len() < 4 {
                return Err(format!(
                    "`points`: a hull needs at least 4 points, got {}",
                    pts.len()
                ));
            }
            Geometry::ConvexHull {
                points: pts
                    .iter()
                    .map(|p| nalgebra::Point3::new(p[0], p[1], p[2]))
                    .collect(),
            }
        }
        "mesh" => {
            if spec.size.is_some() {
                return Err("`size` is not used by meshes: give `scale`".into());
            }
            let rel = spec.path.ok_or("`path` is required for a mesh")?;
            let path = match base_dir {
                Some(b) if rel.is_relative() => b.join(rel),
                _ => rel.clone(),
            };
            let scale = spec.scale.unwrap_or([1.0; 3]);
            finite("scale", &scale)?;
            if scale.contains(&0.0) {
                return Err("`scale`: entries must be non-zero".into());
            }
            let points = read_mesh_vertices(&path, Vector3::from(scale))
                .map_err(|e| format!("`path`: {e}"))?;
            Geometry::ConvexMesh {
                source: path,
                points,
            }
        }
        other => {
            return Err(format!(
                "`shape`: unknown shape \"{other}\" (expected {SHAPES})"
            ));
        }
    })
}

fn pose_of(position: &[f64; 3], rpy: &[f64; 3]) -> Result<IsometryMatrix3<f64>, String> {
    finite("position", position)?;
    finite("rpy", rpy)?;
    Ok(IsometryMatrix3::from_parts(
        Translation3::from(Vector3::from(*position)),
        Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

fn convert_body(
    raw: RawBody,
    is_object: bool,
    base_dir: Option<&Path>,
) -> Result<SceneBody, String> {
    let pose = pose_of(&raw.position, &raw.rpy)?;
    let spec = raw.spec();
    let geometry = if raw.shape == "compound" {
        if raw.size.is_some() || raw.path.is_some() || raw.points.is_some() || raw.wall.is_some() {
            return Err(
                "a compound is made of its `part` entries: `size`, `path`, `points` and `wall` \
                 belong to the parts"
                    .into(),
            );
        }
        if raw.part.is_empty() {
            return Err("a compound needs at least one `[[...part]]` entry".into());
        }
        let mut parts = Vec::with_capacity(raw.part.len());
        for (i, p) in raw.part.iter().enumerate() {
            let at = |m: String| format!("part[{i}]: {m}");
            if p.shape == "compound" {
                return Err(at("parts cannot be compounds themselves".into()));
            }
            let g = shape_geometry(&p.spec(), base_dir).map_err(at)?;
            parts.push((pose_of(&p.position, &p.rpy).map_err(at)?, g));
        }
        Geometry::Compound { parts }
    } else {
        if !raw.part.is_empty() {
            return Err(format!(
                "`part` entries are only for compounds, not for a {}",
                raw.shape
            ));
        }
        shape_geometry(&spec, base_dir)?
    };
    let shape = geometry.to_parry().ok_or(match raw.shape.as_str() {
        "hull" => "`points`: the points are flat or degenerate (their convex hull has no volume)",
        "compound" => "a part is flat or degenerate (its convex hull has no volume)",
        _ => "`path`: the mesh is flat or degenerate (its convex hull has no volume)",
    })?;
    let mass = match (is_object, raw.mass) {
        (true, None) => return Err("`mass` is required for an object".into()),
        (_, Some(m)) if !(m.is_finite() && m > 0.0) => {
            return Err(format!("`mass` = {m}: must be positive"));
        }
        (false, Some(_)) => return Err("`mass`: obstacles are fixed and have no mass".into()),
        (_, m) => m,
    };
    let color = match raw.color {
        None => None,
        Some(RawColor::Name(n)) => Some(palette_color(&n).ok_or_else(|| {
            format!(
                "`color`: unknown colour \"{n}\" (known: {})",
                PALETTE
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?),
        Some(RawColor::Rgb(c)) => {
            if c.iter().any(|v| !(0.0..=1.0).contains(v)) {
                return Err(format!("`color`: {c:?} must be RGB values in 0..1"));
            }
            Some(c)
        }
    };
    let friction = raw.friction.unwrap_or(0.7);
    let restitution = raw.restitution.unwrap_or(0.0);
    if !(friction.is_finite() && friction >= 0.0) {
        return Err(format!("`friction` = {friction}: must be non-negative"));
    }
    if !(0.0..=1.0).contains(&restitution) {
        return Err(format!("`restitution` = {restitution}: must be in 0..1"));
    }
    Ok(SceneBody {
        name: raw.name,
        geometry,
        shape,
        pose,
        color,
        mass,
        friction,
        restitution,
    })
}

/// Fraction of a bowl's rim radius its flat floor spans.
pub const BOWL_FLOOR: f64 = 0.55;
/// Fraction of a plate's rim radius its flat floor spans.
pub const PLATE_FLOOR: f64 = 0.75;
/// Wall pieces in a bowl's or plate's ring.
pub const DISH_SEGMENTS: usize = 16;

/// An open-top bin of outer extents `size` (x, y, height) from five boxes of thickness
/// `wall`; its frame is at the centre of its underside, so `z = 0` stands it on a surface.
///
/// ```
/// let bin = astra_control::scene::bin_geometry([0.3, 0.2, 0.1], 0.01);
/// assert_eq!(bin.convex_parts().len(), 5);
/// let aabb = bin.to_parry().unwrap().compute_local_aabb();
/// assert!((aabb.maxs.x - 0.15).abs() < 1e-6 && aabb.mins.z.abs() < 1e-6);
/// ```
pub fn bin_geometry(size: [f64; 3], wall: f64) -> Geometry {
    let [x, y, h] = size;
    let part = |c: [f64; 3], s: [f64; 3]| {
        (
            IsometryMatrix3::translation(c[0], c[1], c[2]),
            Geometry::Box {
                size: Vector3::from(s),
            },
        )
    };
    Geometry::Compound {
        parts: vec![
            part([0.0, 0.0, wall / 2.0], [x, y, wall]),
            part([0.0, (y - wall) / 2.0, h / 2.0], [x, wall, h]),
            part([0.0, -(y - wall) / 2.0, h / 2.0], [x, wall, h]),
            part([(x - wall) / 2.0, 0.0, h / 2.0], [wall, y - 2.0 * wall, h]),
            part([-(x - wall) / 2.0, 0.0, h / 2.0], [wall, y - 2.0 * wall, h]),
        ],
    }
}

/// A bowl or plate from convex pieces: a flat disc floor of thickness `wall` and a ring of
/// [`DISH_SEGMENTS`] slabs of thickness `wall` flaring out to the rim (`radius` at `height`).
/// Each slab's inner face lies on the cone from `(floor · radius, wall · (1 + sin φ))` to
/// `(radius, height)` (radius, height; φ the cone's angle from the vertical), and its outer
/// lower edge rests on the floor, which reaches out to `floor · radius + wall · cos φ`: no part
/// but the floor comes within `wall` of the surface the dish stands on (every part that close
/// costs the physics a contact). The frame is at the centre of the underside.
///
/// ```
/// use astra_control::scene::{dish_geometry, BOWL_FLOOR, DISH_SEGMENTS};
/// let bowl = dish_geometry(0.08, 0.06, 0.006, BOWL_FLOOR);
/// assert_eq!(bowl.convex_parts().len(), 1 + DISH_SEGMENTS);
/// let aabb = bowl.to_parry().unwrap().compute_local_aabb();
/// assert!(aabb.mins.z > -1e-6 && aabb.maxs.z < 0.06 + 1e-6);
/// ```
pub fn dish_geometry(radius: f64, height: f64, wall: f64, floor: f64) -> Geometry {
    let (phi, z0) = dish_cone(radius, height, wall, floor);
    let r0 = floor * radius;
    let (dr, dz) = (radius - r0, height - z0);
    let length = dr.hypot(dz);
    // The slab's long axis (local z) tilts outward by phi; local x is its outward normal.
    let normal = Vector3::new(phi.cos(), 0.0, -phi.sin());
    let center = Vector3::new(r0 + dr / 2.0, 0.0, z0 + dz / 2.0) + normal * (wall / 2.0);
    let width = 2.0 * radius * (std::f64::consts::PI / DISH_SEGMENTS as f64).tan();
    let mut parts = vec![(
        IsometryMatrix3::translation(0.0, 0.0, wall / 2.0),
        Geometry::Cylinder {
            radius: r0 + wall * phi.cos(),
            length: wall,
        },
    )];
    for i in 0..DISH_SEGMENTS {
        let theta = 2.0 * std::f64::consts::PI * i as f64 / DISH_SEGMENTS as f64;
        let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), theta);
        parts.push((
            IsometryMatrix3::from_parts(
                Translation3::from(turn * center),
                turn * Rotation3::from_axis_angle(&Vector3::y_axis(), phi),
            ),
            Geometry::Box {
                size: Vector3::new(wall, width, length),
            },
        ));
    }
    Geometry::Compound { parts }
}

/// The inner cone of [`dish_geometry`]: its angle φ from the vertical and the height
/// `wall · (1 + sin φ)` where it starts at the floor's edge (a fixed point, found by
/// iteration).
pub fn dish_cone(radius: f64, height: f64, wall: f64, floor: f64) -> (f64, f64) {
    let dr = radius - floor * radius;
    let mut phi = dr.atan2(height - wall);
    for _ in 0..50 {
        phi = dr.atan2(height - wall * (1.0 + phi.sin()));
    }
    (phi, wall * (1.0 + phi.sin()))
}
