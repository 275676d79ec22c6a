//! Typed errors of loading robot descriptions and of kinematics queries.

use std::path::PathBuf;

/// Where in a source file something was found: the file (or `<string>` for in-memory input) and,
/// when known, the 1-based line and column.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The file the description was read from, or `<string>`.
    pub source: String,
    /// 1-based line and column, when known.
    pub position: Option<(u32, u32)>,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.position {
            Some((line, column)) => write!(f, "{}:{}:{}", self.source, line, column),
            None => write!(f, "{}", self.source),
        }
    }
}

/// 1-based line and column of byte `offset` in `text` (clamped to its end), for messages about
/// text files such as TOML sidecars and scenes.
///
/// ```
/// assert_eq!(astra_robots::error::line_column("a = 1\nb = ?", 10), (2, 5));
/// ```
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let before = &text[..end];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// Everything that can go wrong while loading a URDF (and its sidecar) into a
/// [`RobotModel`](crate::RobotModel). Every variant names the file, the element and the problem.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// A file could not be read.
    #[error("cannot read {path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// The XML is not well formed.
    #[error("{location}: XML syntax error: {message}")]
    XmlSyntax {
        /// File, line and column of the error.
        location: Box<Location>,
        /// The parser's message.
        message: String,
    },
    /// The XML is well formed but is not a valid URDF document (a missing required element
    /// or attribute, a wrong root element).
    #[error("{location}: invalid URDF: {message}")]
    InvalidUrdf {
        /// File, and line where known.
        location: Box<Location>,
        /// What is wrong.
        message: String,
    },
    /// A numeric attribute does not hold the expected count of finite numbers.
    #[error("{location}: <{element}> attribute `{attribute}` = \"{value}\": {reason}")]
    InvalidNumber {
        /// File, line and column of the element.
        location: Box<Location>,
        /// The element name.
        element: String,
        /// The attribute name.
        attribute: String,
        /// The attribute's text.
        value: String,
        /// What is wrong (not a number, NaN, infinite, wrong count).
        reason: String,
    },
    /// Two links or two joints share a name.
    #[error("{location}: duplicate {kind} name `{name}`")]
    DuplicateName {
        /// File and line of the second definition.
        location: Box<Location>,
        /// `link` or `joint`.
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// A joint names a parent or child link that does not exist.
    #[error("{location}: joint `{joint}` names unknown {role} link `{link}`")]
    UnknownLink {
        /// File and line of the joint.
        location: Box<Location>,
        /// The joint.
        joint: String,
        /// `parent` or `child`.
        role: &'static str,
        /// The missing link name.
        link: String,
    },
    /// A link is the child of more than one joint.
    #[error("{location}: link `{link}` is the child of two joints (`{first}` and `{second}`)")]
    MultipleParents {
        /// File and line of the second joint.
        location: Box<Location>,
        /// The link.
        link: String,
        /// The first joint.
        first: String,
        /// The second joint.
        second: String,
    },
    /// The joints form a cycle.
    #[error("{location}: the kinematic graph has a cycle through links {links:?}")]
    Cycle {
        /// The file.
        location: Box<Location>,
        /// Links on the cycle.
        links: Vec<String>,
    },
    /// The description does not form a single tree.
    #[error("{location}: the robot must have exactly one root link, found {roots:?}")]
    RootCount {
        /// The file.
        location: Box<Location>,
        /// Every link without a parent joint (empty when there are none).
        roots: Vec<String>,
    },
    /// A joint's lower position limit exceeds its upper one.
    #[error("{location}: joint `{joint}` has lower limit {lower} > upper limit {upper}")]
    InvalidLimits {
        /// File and line of the joint.
        location: Box<Location>,
        /// The joint.
        joint: String,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// A negative velocity or effort limit.
    #[error("{location}: joint `{joint}` has a negative {field} limit {value}")]
    NegativeLimit {
        /// File and line of the joint.
        location: Box<Location>,
        /// The joint.
        joint: String,
        /// `velocity`, `effort`, `acceleration` or `jerk`.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A revolute or prismatic joint without a `<limit>` element.
    #[error("{location}: {kind} joint `{joint}` has no <limit> element")]
    MissingLimit {
        /// File and line of the joint.
        location: Box<Location>,
        /// The joint.
        joint: String,
        /// The joint type.
        kind: &'static str,
    },
    /// A movable joint whose axis is (numerically) zero.
    #[error("{location}: joint `{joint}` has a zero axis {axis:?}")]
    ZeroAxis {
        /// File and line of the joint.
        location: Box<Location>,
        /// The joint.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A joint type this library cannot model (floating, planar, spherical).
    #[error(
        "{location}: joint `{joint}` has type `{kind}`, which is unsupported (only revolute, continuous, prismatic and fixed joints are)"
    )]
    UnsupportedJoint {
        /// File and line of the joint.
        location: Box<Location>,
        /// The joint.
        joint: String,
        /// The joint type as written.
        kind: String,
    },
    /// A mimic joint refers to a joint that is missing, fixed, or itself a mimic.
    #[error("{location}: joint `{joint}` mimics `{target}`: {reason}")]
    InvalidMimic {
        /// File and line of the joint.
        location: Box<Location>,
        /// The mimic joint.
        joint: String,
        /// The joint it mimics.
        target: String,
        /// What is wrong.
        reason: String,
    },
    /// A mesh file referenced by a collision element does not exist.
    #[error("{location}: link `{link}`: collision mesh `{filename}` not found (tried {tried:?})")]
    MissingMesh {
        /// File and line of the element.
        location: Box<Location>,
        /// The link.
        link: String,
        /// The filename as written in the URDF.
        filename: String,
        /// Every path that was tried.
        tried: Vec<PathBuf>,
    },
    /// A mesh file exists but cannot be used.
    #[error("mesh {path}: {reason}")]
    InvalidMesh {
        /// The mesh file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A geometry with a non-positive or otherwise unusable size.
    #[error("{location}: link `{link}`: invalid geometry: {reason}")]
    InvalidGeometry {
        /// File and line of the element.
        location: Box<Location>,
        /// The link.
        link: String,
        /// What is wrong.
        reason: String,
    },
    /// The sidecar TOML file is malformed or refers to unknown links or joints.
    #[error("sidecar {source_name}: {message}")]
    Sidecar {
        /// The sidecar file, or `<string>`.
        source_name: String,
        /// What is wrong, naming the key.
        message: String,
    },
}

/// Errors of kinematics queries (FK, Jacobians) on a loaded model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The configuration vector has the wrong length.
    #[error("configuration has {got} values, the model has {expected} independent joints")]
    WrongDimension {
        /// The model's number of independent joints.
        expected: usize,
        /// The length passed.
        got: usize,
    },
    /// A configuration value is NaN or infinite.
    #[error("configuration value {index} (joint `{joint}`) is not finite: {value}")]
    NonFinite {
        /// Index into the configuration.
        index: usize,
        /// The joint it drives.
        joint: String,
        /// The value.
        value: f64,
    },
    /// The output Jacobian has the wrong number of columns.
    #[error("jacobian buffer has {got} columns, the model has {expected} independent joints")]
    JacobianShape {
        /// Expected columns.
        expected: usize,
        /// Columns passed.
        got: usize,
    },
    /// The workspace was made for a different model.
    #[error("kinematics data was created for a model with {got} links, this one has {expected}")]
    DataMismatch {
        /// The model's link count.
        expected: usize,
        /// The data's link count.
        got: usize,
    },
}

/// Errors of dynamics queries ([`crate::inverse_dynamics`] and its relatives).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    /// The configuration or the workspace is wrong (as for kinematics).
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// A velocity, acceleration or output has the wrong length.
    #[error("{what} has {got} values, the model has {expected} independent joints")]
    WrongDimension {
        /// Which argument.
        what: &'static str,
        /// The model's number of independent joints.
        expected: usize,
        /// The length passed.
        got: usize,
    },
    /// A velocity, acceleration or the gravity vector holds NaN or an infinity.
    #[error("{what} value {index} is not finite: {value}")]
    NonFinite {
        /// Which argument.
        what: &'static str,
        /// Index into it.
        index: usize,
        /// The value.
        value: f64,
    },
}

/// Errors of looking things up by name or of parsing a configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LookupError {
    /// No link (frame) of that name.
    #[error("unknown frame `{name}` (the model's frames: {known})")]
    UnknownFrame {
        /// The name asked for.
        name: String,
        /// Comma-separated known names.
        known: String,
    },
    /// No joint of that name.
    #[error("unknown joint `{name}`")]
    UnknownJoint {
        /// The name asked for.
        name: String,
    },
    /// The tip is not below the base in the tree.
    #[error("`{tip}` is not a descendant of `{base}`: no serial chain between them")]
    NotAChain {
        /// The base frame.
        base: String,
        /// The tip frame.
        tip: String,
    },
    /// A configuration could not be parsed.
    #[error("invalid configuration `{input}`: {reason}")]
    InvalidConfiguration {
        /// What was given.
        input: String,
        /// Why it is not a configuration of this model.
        reason: String,
    },
}
