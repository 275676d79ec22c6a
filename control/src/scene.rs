//! Scenes: the fixed obstacles and movable objects around the robot, read from TOML.
//!
//! ```toml
//! [robot]                   # optional
//! start = "ready"           # a named configuration or comma-separated joint values
//!
//! [[obstacle]]              # fixed
//! name = "table"
//! shape = "box"             # box | sphere | cylinder | capsule | mesh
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
//! A mesh entry has `shape = "mesh"`, `path = "file.stl"` (STL or OBJ, relative to the scene
//! file; its convex hull is used) and an optional `scale = [sx, sy, sz]` instead of `size`.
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
    position: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
    mass: Option<f64>,
    color: Option<RawColor>,
    friction: Option<f64>,
    restitution: Option<f64>,
}

impl Scene {
    /// Reads a scene file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, SceneError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|reason| SceneError::Io {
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

fn convert_body(
    raw: RawBody,
    is_object: bool,
    base_dir: Option<&Path>,
) -> Result<SceneBody, String> {
    finite("position", &raw.position)?;
    finite("rpy", &raw.rpy)?;
    let size = raw.size.as_deref();
    let need = |n: usize, what: &str| -> Result<Vec<f64>, String> {
        let s = size.ok_or_else(|| format!("`size` is required for a {} ({what})", raw.shape))?;
        if s.len() != n {
            return Err(format!(
                "`size`: a {} needs {n} value(s) ({what}), got {}",
                raw.shape,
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
    if raw.shape != "mesh" && (raw.path.is_some() || raw.scale.is_some()) {
        return Err(format!(
            "`path` and `scale` are only for meshes, not for a {}",
            raw.shape
        ));
    }
    let geometry = match raw.shape.as_str() {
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
        "mesh" => {
            if raw.size.is_some() {
                return Err("`size` is not used by meshes: give `scale`".into());
            }
            let rel = raw.path.as_ref().ok_or("`path` is required for a mesh")?;
            let path = match base_dir {
                Some(b) if rel.is_relative() => b.join(rel),
                _ => rel.clone(),
            };
            let scale = raw.scale.unwrap_or([1.0; 3]);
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
                "`shape`: unknown shape \"{other}\" (expected box, sphere, cylinder, capsule or mesh)"
            ));
        }
    };
    let shape = geometry
        .to_parry()
        .ok_or("`path`: the mesh is flat or degenerate (its convex hull has no volume)")?;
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
        pose: IsometryMatrix3::from_parts(
            Translation3::from(Vector3::from(raw.position)),
            Rotation3::from_euler_angles(raw.rpy[0], raw.rpy[1], raw.rpy[2]),
        ),
        color,
        mass,
        friction,
        restitution,
    })
}
