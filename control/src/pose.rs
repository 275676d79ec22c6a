//! Poses written by people and other tools: `x,y,z,qx,qy,qz,qw` strings (`--pose`,
//! `--goal-pose`) and JSON lines `{"position": [x, y, z], "quaternion_xyzw": [x, y, z, w]}`
//! (`--pose-file`).
//!
//! ```
//! let p = astra_control::pose::parse("0.5, 0, 0.3, 1, 0, 0, 0")?;
//! assert_eq!(p.translation.vector.x, 0.5);
//! let q = astra_control::pose::parse_json(r#"{"position": [0.5, 0, 0.3], "quaternion_xyzw": [2, 0, 0, 0]}"#)?;
//! assert!((q.rotation.matrix() - p.rotation.matrix()).norm() < 1e-12); // normalised
//! assert!(astra_control::pose::parse("0.5, 0, 0.3, 0, 0, 0, 0").is_err());
//! # Ok::<(), astra_control::pose::PoseError>(())
//! ```

use nalgebra::{IsometryMatrix3, Quaternion, Translation3, UnitQuaternion};
use serde::Deserialize;

/// A pose that cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// A field is not a number.
    #[error("`{0}` is not a number")]
    NotANumber(String),
    /// Not seven numbers.
    #[error("a pose is 7 numbers x,y,z,qx,qy,qz,qw; got {0}")]
    Count(usize),
    /// NaN or infinite.
    #[error("the pose has a value that is not a finite number")]
    NotFinite,
    /// The quaternion cannot be normalised.
    #[error("the quaternion cannot be normalised (its length is zero or overflows)")]
    ZeroQuaternion,
    /// A JSON line of another shape.
    #[error("expected {{\"position\":[x,y,z],\"quaternion_xyzw\":[x,y,z,w]}} ({0})")]
    Json(String),
}

/// The pose at `position` (m) with the rotation of the quaternion `xyzw` (normalised).
pub fn from_parts(position: [f64; 3], xyzw: [f64; 4]) -> Result<IsometryMatrix3<f64>, PoseError> {
    if position.iter().chain(&xyzw).any(|v| !v.is_finite()) {
        return Err(PoseError::NotFinite);
    }
    let q = Quaternion::new(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
    // Also refuses a quaternion whose squared norm overflows or underflows.
    let norm = q.norm();
    if !(norm.is_finite() && norm > 1e-9) {
        return Err(PoseError::ZeroQuaternion);
    }
    let r = UnitQuaternion::from_quaternion(q);
    Ok(IsometryMatrix3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        r.to_rotation_matrix(),
    ))
}

/// Reads `x,y,z,qx,qy,qz,qw` (metres; the quaternion normalised).
pub fn parse(text: &str) -> Result<IsometryMatrix3<f64>, PoseError> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<f64>()
                .map_err(|_| PoseError::NotANumber(s.trim().to_string()))
        })
        .collect::<Result<_, _>>()?;
    if values.len() != 7 {
        return Err(PoseError::Count(values.len()));
    }
    from_parts(
        [values[0], values[1], values[2]],
        [values[3], values[4], values[5], values[6]],
    )
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseLine {
    position: [f64; 3],
    quaternion_xyzw: [f64; 4],
}

/// Reads a JSON line `{"position": [x, y, z], "quaternion_xyzw": [x, y, z, w]}`.
pub fn parse_json(line: &str) -> Result<IsometryMatrix3<f64>, PoseError> {
    let p: PoseLine = serde_json::from_str(line).map_err(|e| PoseError::Json(e.to_string()))?;
    from_parts(p.position, p.quaternion_xyzw)
}
