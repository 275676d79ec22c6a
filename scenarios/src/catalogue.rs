//! The object catalogue (`scenarios/catalogue.toml`): the objects and containers task suites
//! are made of, with their shapes, colours, sizes, masses and how they are grasped.
//!
//! An `[[object]]` has a `name` (the noun prompts use), the shape fields of a scene-file body
//! (`shape`, `size`, `points`, `rpy`, `[[object.part]]`s) at the regular size, `mass` (kg),
//! `friction`, the `colors` it comes in (palette names), its `difficulty` at the regular size
//! and its `grasp` (`any`, `short_axis` or `none` for distractor-only objects). A `[[container]]`
//! has `name`, `shape` (`bin`, `bowl` or `plate`), `size`, an optional `wall` and `colors`.
//! Errors name the file, the entry and the field.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use astra_control::scene::{PALETTE, Scene, SceneBody, palette_color};
use serde::{Deserialize, Serialize};

/// Widest opening the expert may ask of the Franka Hand (its 80 mm less 5 mm clearance).
pub const MAX_GRASP_WIDTH: f64 = 0.075;

/// The tallest a height jitter ([`crate::suite::Split::stretch`]) makes an object: this many
/// times its narrower horizontal extent (the bottle, 17 cm on a 5.6 cm footprint, is 3.04).
pub const MAX_ASPECT: f64 = 3.0;

/// An object's size variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Size {
    /// Every length × 0.75.
    Small,
    /// As in the catalogue.
    Regular,
    /// Every length × 1.25.
    Large,
}

impl Size {
    /// The length scale.
    pub fn scale(self) -> f64 {
        match self {
            Size::Small => 0.75,
            Size::Regular => 1.0,
            Size::Large => 1.25,
        }
    }

    /// The word prompts use (`None` for regular).
    pub fn word(self) -> Option<&'static str> {
        match self {
            Size::Small => Some("small"),
            Size::Regular => None,
            Size::Large => Some("large"),
        }
    }
}

/// The paper's difficulty levels (appendix, "ManiSkill Difficulty Levels").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Difficulty {
    /// Spherical, regular size.
    Easy,
    /// Elongated or small.
    Medium,
    /// Oversized, non-spherical or thin.
    Hard,
}

impl Difficulty {
    /// All three, easiest first.
    pub const ALL: [Difficulty; 3] = [Difficulty::Easy, Difficulty::Medium, Difficulty::Hard];

    /// `easy`, `medium` or `hard` (as suites and results write it).
    pub fn name(self) -> &'static str {
        match self {
            Difficulty::Easy => "easy",
            Difficulty::Medium => "medium",
            Difficulty::Hard => "hard",
        }
    }

    /// The level named `name` ([`Self::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|d| d.name() == name)
    }
}

/// How the expert grasps an object from above.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspKind {
    /// Round about the vertical: any yaw.
    Any,
    /// Across the shorter horizontal side, parallel to the sides.
    ShortAxis,
    /// Not a target (distractors only).
    None,
}

/// A catalogue object.
#[derive(Debug, Clone)]
pub struct ObjectType {
    /// The noun prompts use.
    pub name: String,
    /// Mass at the regular size (kg).
    pub mass: f64,
    /// Friction coefficient.
    pub friction: f64,
    /// The colours it comes in.
    pub colors: Vec<String>,
    /// Difficulty at the regular size.
    pub difficulty: Difficulty,
    /// How it is grasped.
    pub grasp: GraspKind,
    /// The shape fields as written (scene-file syntax), for scaling.
    shape: toml::Table,
}

/// A catalogue container.
#[derive(Debug, Clone)]
pub struct ContainerType {
    /// The noun prompts use.
    pub name: String,
    /// The colours it comes in.
    pub colors: Vec<String>,
    shape: toml::Table,
}

/// The catalogue.
#[derive(Debug, Clone)]
pub struct Catalogue {
    /// The file it was read from (`<inline>` for text).
    pub source: String,
    /// Objects.
    pub objects: Vec<ObjectType>,
    /// Containers.
    pub containers: Vec<ContainerType>,
}

/// A catalogue or suite problem, naming the file, the entry and the field.
#[derive(Debug, thiserror::Error)]
pub enum CatalogueError {
    /// The file could not be read.
    #[error("cannot read {path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// The contents are wrong.
    #[error("{source_name}: {entry}: {message}")]
    Invalid {
        /// The file.
        source_name: String,
        /// The entry (`object[3] "cube"`, `task[2] "red_apple_into_blue_bin"`, `top level`).
        entry: String,
        /// What is wrong, naming the field.
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCatalogue {
    #[serde(default)]
    object: Vec<toml::Table>,
    #[serde(default)]
    container: Vec<toml::Table>,
}

/// Shape fields a catalogue entry passes on to the scene body.
const SHAPE_KEYS: &[&str] = &[
    "shape", "size", "points", "rpy", "part", "wall", "path", "scale",
];

/// Where a TOML file failed to deserialise, as an error's entry: `top level, line L, column
/// C` at the value of the wrong type or the key not known (`top level` where the error has no
/// place).
pub(crate) fn toml_entry(text: &str, e: &toml::de::Error) -> String {
    e.span().map_or("top level".to_string(), |s| {
        let (line, column) = astra_robots::error::line_column(text, s.start);
        format!("top level, line {line}, column {column}")
    })
}

impl Catalogue {
    /// Reads a catalogue file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, CatalogueError> {
        let path = path.as_ref();
        let text = astra_fs::read_text(path).map_err(|reason| CatalogueError::Io {
            path: path.to_path_buf(),
            reason,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The catalogue shipped in `scenarios/catalogue.toml`.
    pub fn builtin() -> Self {
        Self::from_toml_str(
            include_str!("../catalogue.toml"),
            "scenarios/catalogue.toml",
        )
        .expect("the built-in catalogue is valid (tested)")
    }

    /// Parses catalogue TOML; `source_name` appears in errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, CatalogueError> {
        let invalid = |entry: String, message: String| CatalogueError::Invalid {
            source_name: source_name.to_string(),
            entry,
            message,
        };
        let raw: RawCatalogue = toml::from_str(text).map_err(|e| {
            invalid(
                crate::catalogue::toml_entry(text, &e),
                e.message().trim().replace('\n', " "),
            )
        })?;
        let mut names = HashSet::new();
        let mut objects = Vec::new();
        for (i, t) in raw.object.iter().enumerate() {
            let name = t.get("name").and_then(|v| v.as_str()).unwrap_or("");
            let entry = format!("object[{i}] \"{name}\"");
            let o = parse_object(t).map_err(|m| invalid(entry.clone(), m))?;
            if !names.insert(o.name.clone()) {
                return Err(invalid(
                    entry,
                    format!("`name`: \"{}\" is used twice", o.name),
                ));
            }
            // The shape must build at every size.
            for size in [Size::Small, Size::Regular, Size::Large] {
                o.body("probe", "gray", size, [0.0; 3], 0.0)
                    .map_err(|m| invalid(entry.clone(), m))?;
            }
            objects.push(o);
        }
        let mut containers = Vec::new();
        for (i, t) in raw.container.iter().enumerate() {
            let name = t.get("name").and_then(|v| v.as_str()).unwrap_or("");
            let entry = format!("container[{i}] \"{name}\"");
            let c = parse_container(t).map_err(|m| invalid(entry.clone(), m))?;
            if !names.insert(c.name.clone()) {
                return Err(invalid(
                    entry,
                    format!("`name`: \"{}\" is used twice", c.name),
                ));
            }
            c.body("probe", "gray", [0.0; 3], 0.0)
                .map_err(|m| invalid(entry.clone(), m))?;
            containers.push(c);
        }
        Ok(Self {
            source: source_name.to_string(),
            objects,
            containers,
        })
    }

    /// An object type by name.
    pub fn object(&self, name: &str) -> Option<&ObjectType> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// A container type by name.
    pub fn container(&self, name: &str) -> Option<&ContainerType> {
        self.containers.iter().find(|c| c.name == name)
    }
}

fn colors_of(t: &toml::Table) -> Result<Vec<String>, String> {
    let list = t
        .get("colors")
        .and_then(|v| v.as_array())
        .ok_or("`colors` is required: a list of palette names")?;
    let mut out = Vec::new();
    for v in list {
        let c = v.as_str().ok_or("`colors`: entries must be strings")?;
        if palette_color(c).is_none() {
            return Err(format!(
                "`colors`: unknown colour \"{c}\" (known: {})",
                PALETTE
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        out.push(c.to_string());
    }
    if out.is_empty() {
        return Err("`colors` must list at least one colour".into());
    }
    Ok(out)
}

fn split_shape(t: &toml::Table, allowed: &[&str]) -> Result<(String, toml::Table), String> {
    let name = t
        .get("name")
        .and_then(|v| v.as_str())
        .ok_or("`name` is required")?
        .to_string();
    if crate::language::words(&name) != [name.clone()] {
        return Err(format!(
            "`name`: \"{name}\" must be one lower-case word (underscores allowed)"
        ));
    }
    let mut shape = toml::Table::new();
    for (k, v) in t {
        if SHAPE_KEYS.contains(&k.as_str()) {
            shape.insert(k.clone(), v.clone());
        } else if !allowed.contains(&k.as_str()) {
            return Err(format!("unknown field `{k}`"));
        }
    }
    Ok((name, shape))
}

fn parse_object(t: &toml::Table) -> Result<ObjectType, String> {
    let (name, shape) = split_shape(
        t,
        &["name", "mass", "friction", "colors", "difficulty", "grasp"],
    )?;
    let num = |k: &str| -> Result<f64, String> {
        let v = t.get(k).ok_or(format!("`{k}` is required"))?;
        let x = v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .ok_or(format!("`{k}` must be a number"))?;
        if !(x.is_finite() && x > 0.0) {
            return Err(format!("`{k}` = {x}: must be positive"));
        }
        Ok(x)
    };
    let parse_enum = |k: &str| -> Result<toml::Value, String> {
        t.get(k).cloned().ok_or(format!("`{k}` is required"))
    };
    let difficulty: Difficulty = parse_enum("difficulty")?
        .try_into()
        .map_err(|_| "`difficulty` must be easy, medium or hard".to_string())?;
    let grasp: GraspKind = parse_enum("grasp")?
        .try_into()
        .map_err(|_| "`grasp` must be any, short_axis or none".to_string())?;
    Ok(ObjectType {
        name,
        mass: num("mass")?,
        friction: num("friction")?,
        colors: colors_of(t)?,
        difficulty,
        grasp,
        shape,
    })
}

fn parse_container(t: &toml::Table) -> Result<ContainerType, String> {
    let (name, shape) = split_shape(t, &["name", "colors"])?;
    match shape.get("shape").and_then(|v| v.as_str()) {
        Some("bin" | "bowl" | "plate") => {}
        other => {
            return Err(format!(
                "`shape`: a container is a bin, bowl or plate, not {other:?}"
            ));
        }
    }
    Ok(ContainerType {
        name,
        colors: colors_of(t)?,
        shape,
    })
}

/// Multiplies every length of a scene-syntax shape table by `s` (sizes, points, part
/// positions; not angles or wall thicknesses).
fn scaled(shape: &toml::Table, s: f64) -> toml::Table {
    fn scale_value(v: &toml::Value, s: f64) -> toml::Value {
        match v {
            toml::Value::Float(f) => toml::Value::Float(f * s),
            toml::Value::Integer(i) => toml::Value::Float(*i as f64 * s),
            toml::Value::Array(a) => {
                toml::Value::Array(a.iter().map(|x| scale_value(x, s)).collect())
            }
            other => other.clone(),
        }
    }
    let mut out = shape.clone();
    for key in ["size", "points", "position"] {
        if let Some(v) = out.get_mut(key) {
            *v = scale_value(v, s);
        }
    }
    if let Some(toml::Value::Array(parts)) = out.get_mut("part") {
        for p in parts.iter_mut() {
            if let toml::Value::Table(pt) = p {
                *pt = scaled(pt, s);
            }
        }
    }
    out
}

/// Builds one scene body from shape fields plus placement, through the scene-file parser (so
/// catalogue entries obey exactly the scene format's rules).
fn build_body(
    kind: &str,
    shape: &toml::Table,
    extra: toml::Table,
    position: [f64; 3],
    yaw: f64,
) -> Result<SceneBody, String> {
    let mut t = shape.clone();
    for (k, v) in extra {
        t.insert(k, v);
    }
    // Yaw about the table's vertical, after the entry's own orientation.
    let base = t
        .get("rpy")
        .and_then(|v| v.clone().try_into::<[f64; 3]>().ok())
        .unwrap_or([0.0; 3]);
    let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw)
        * nalgebra::Rotation3::from_euler_angles(base[0], base[1], base[2]);
    let (rr, rp, ry) = r.euler_angles();
    t.insert(
        "rpy".into(),
        toml::Value::try_from([rr, rp, ry]).map_err(|e| e.to_string())?,
    );
    t.insert(
        "position".into(),
        toml::Value::try_from(position).map_err(|e| e.to_string())?,
    );
    let mut doc = toml::Table::new();
    doc.insert(kind.into(), toml::Value::Array(vec![toml::Value::Table(t)]));
    let text = toml::to_string(&doc).map_err(|e| e.to_string())?;
    let scene = Scene::from_toml_str(&text, "<catalogue>", None).map_err(|e| match e {
        astra_control::SceneError::Invalid { message, .. } => message,
        other => other.to_string(),
    })?;
    scene
        .bodies()
        .next()
        .cloned()
        .ok_or_else(|| "no body built".to_string())
}

impl ObjectType {
    /// The object as a scene body named `name`, in colour `color` and size `size`, with its
    /// frame at `position` and turned by `yaw` about the vertical. Its mass scales with the
    /// cube of the size.
    pub fn body(
        &self,
        name: &str,
        color: &str,
        size: Size,
        position: [f64; 3],
        yaw: f64,
    ) -> Result<SceneBody, String> {
        self.body_scaled(name, color, size.scale(), position, yaw)
    }

    /// [`Self::body`] with every length of the catalogue shape multiplied by `scale` (a size's
    /// [`Size::scale`], times a split's scale jitter, [`crate::suite::Split::scale`]).
    pub fn body_scaled(
        &self,
        name: &str,
        color: &str,
        scale: f64,
        position: [f64; 3],
        yaw: f64,
    ) -> Result<SceneBody, String> {
        self.body_shaped(name, color, scale, 1.0, position, yaw)
    }

    /// Whether a height jitter applies to it ([`crate::suite::Split::stretch`]): a box or a
    /// cylinder in the catalogue's own orientation, whose height is one of its sizes.
    pub fn stretches(&self) -> bool {
        self.height_index().is_some()
    }

    /// The index of the height in the shape's `size`: a box's third, a cylinder's second
    /// (its length along its own z); `None` for other shapes and turned entries.
    fn height_index(&self) -> Option<usize> {
        if self.shape.contains_key("rpy") {
            return None;
        }
        match self.shape.get("shape").and_then(toml::Value::as_str) {
            Some("box") => Some(2),
            Some("cylinder") => Some(1),
            _ => None,
        }
    }

    /// The largest height factor ([`Self::body_shaped`]'s `stretch`) that keeps it no taller
    /// than [`MAX_ASPECT`] times its narrower horizontal extent (the same at every length
    /// scale); 1 for kinds that do not [`Self::stretches`], and never below 1.
    pub fn max_stretch(&self) -> f64 {
        let size: Vec<f64> = self
            .shape
            .get("size")
            .and_then(|v| v.clone().try_into().ok())
            .unwrap_or_default();
        let (height, narrow) = match self.height_index() {
            Some(2) => (
                size.get(2).copied(),
                size.first().zip(size.get(1)).map(|(x, y)| x.min(*y)),
            ),
            Some(_) => (size.get(1).copied(), size.first().map(|r| 2.0 * r)),
            None => (None, None),
        };
        match (height, narrow) {
            (Some(h), Some(w)) if h > 0.0 && w > 0.0 => (MAX_ASPECT * w / h).max(1.0),
            _ => 1.0,
        }
    }

    /// [`Self::body_scaled`] with its height multiplied by `stretch` too (boxes and cylinders,
    /// [`Self::stretches`]; other shapes must have `stretch` 1). The mass follows `scale`
    /// alone: a taller box is a hollower one, so the grip forces stay those of its kind.
    pub fn body_shaped(
        &self,
        name: &str,
        color: &str,
        scale: f64,
        stretch: f64,
        position: [f64; 3],
        yaw: f64,
    ) -> Result<SceneBody, String> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(format!(
                "{}: scale {scale} is not a positive number",
                self.name
            ));
        }
        if !(stretch.is_finite() && stretch > 0.0) {
            return Err(format!(
                "{}: stretch {stretch} is not a positive number",
                self.name
            ));
        }
        let s = scale;
        let mut shape = scaled(&self.shape, s);
        if stretch != 1.0 {
            let i = self.height_index().ok_or_else(|| {
                format!(
                    "{}: only boxes and cylinders stretch (stretch {stretch})",
                    self.name
                )
            })?;
            if let Some(toml::Value::Array(size)) = shape.get_mut("size")
                && let Some(toml::Value::Float(h)) = size.get_mut(i)
            {
                *h *= stretch;
            }
        }
        let mut extra = toml::Table::new();
        extra.insert("name".into(), name.into());
        extra.insert("color".into(), color.into());
        extra.insert("mass".into(), (self.mass * s * s * s).into());
        extra.insert("friction".into(), self.friction.into());
        build_body("object", &shape, extra, position, yaw)
    }

    /// The paper's difficulty of this object at `size`: small makes easy medium, large makes
    /// anything hard.
    pub fn difficulty_at(&self, size: Size) -> Difficulty {
        match size {
            Size::Small => self.difficulty.max(Difficulty::Medium),
            Size::Regular => self.difficulty,
            Size::Large => Difficulty::Hard,
        }
    }

    /// The width the fingers must open to at `size` to grasp it from above as its
    /// [`GraspKind`] says: the shorter horizontal extent of its bounding box (`None` for
    /// distractor-only objects).
    pub fn grasp_width(&self, size: Size) -> Option<f64> {
        self.grasp_width_scaled(size.scale())
    }

    /// [`Self::grasp_width`] at a length scale (see [`Self::body_scaled`]).
    pub fn grasp_width_scaled(&self, scale: f64) -> Option<f64> {
        if self.grasp == GraspKind::None {
            return None;
        }
        let body = self
            .body_scaled("probe", "gray", scale, [0.0; 3], 0.0)
            .ok()?;
        let aabb = body
            .shape
            .compute_aabb(&astra_robots::geometry::to_parry_pose(&body.pose));
        let ext = aabb.maxs - aabb.mins;
        Some(ext.x.min(ext.y) as f64)
    }
}

/// The space inside a container, in its frame (origin at the centre of its underside).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Interior {
    /// A bin: inside its walls, above its floor, below its rim.
    Box {
        /// Inner half extents along x and y (m).
        half: [f64; 2],
        /// Top of the floor (m).
        floor: f64,
        /// Rim height (m).
        rim: f64,
    },
    /// A bowl or plate: within its rim radius, above its floor.
    Round {
        /// Rim radius (m).
        radius: f64,
        /// Top of the floor (m).
        floor: f64,
        /// Rim height (m).
        rim: f64,
    },
}

impl Interior {
    /// Whether a point (in the container's frame) is inside, up to `above` metres over the
    /// rim.
    pub fn contains(&self, p: &nalgebra::Point3<f64>, above: f64) -> bool {
        match *self {
            Interior::Box { half, floor, rim } => {
                p.x.abs() < half[0] && p.y.abs() < half[1] && p.z > floor && p.z < rim + above
            }
            Interior::Round { radius, floor, rim } => {
                p.x.hypot(p.y) < radius && p.z > floor && p.z < rim + above
            }
        }
    }

    /// The rim height (m).
    pub fn rim(&self) -> f64 {
        match *self {
            Interior::Box { rim, .. } | Interior::Round { rim, .. } => rim,
        }
    }

    /// The floor's top (m).
    pub fn floor(&self) -> f64 {
        match *self {
            Interior::Box { floor, .. } | Interior::Round { floor, .. } => floor,
        }
    }
}

impl ContainerType {
    /// Its interior (from its shape and size; walls as the scene format's defaults).
    pub fn interior(&self) -> Interior {
        let size: Vec<f64> = self
            .shape
            .get("size")
            .and_then(|v| v.clone().try_into().ok())
            .unwrap_or_default();
        let kind = self
            .shape
            .get("shape")
            .and_then(|v| v.as_str())
            .unwrap_or("");
        let wall = self.shape.get("wall").and_then(|v| v.as_float());
        match (kind, size.as_slice()) {
            ("bin", [x, y, h]) => {
                let w = wall.unwrap_or(0.01);
                Interior::Box {
                    half: [x / 2.0 - w, y / 2.0 - w],
                    floor: w,
                    rim: *h,
                }
            }
            (_, [r, h, ..]) => Interior::Round {
                radius: *r,
                floor: wall.unwrap_or(if kind == "bowl" { 0.006 } else { 0.005 }),
                rim: *h,
            },
            _ => Interior::Round {
                radius: 0.0,
                floor: 0.0,
                rim: 0.0,
            },
        }
    }

    /// The container as a fixed scene body (an obstacle) at `position` (its underside's
    /// centre), turned by `yaw`.
    pub fn body(
        &self,
        name: &str,
        color: &str,
        position: [f64; 3],
        yaw: f64,
    ) -> Result<SceneBody, String> {
        let mut extra = toml::Table::new();
        extra.insert("name".into(), name.into());
        extra.insert("color".into(), color.into());
        build_body("obstacle", &self.shape, extra, position, yaw)
    }
}
