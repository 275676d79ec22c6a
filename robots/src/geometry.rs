//! Collision and visual geometry: primitive shapes, convex hulls of STL/OBJ meshes, and their
//! conversion to parry3d shapes.
//!
//! Kinematics is f64 (nalgebra); parry3d 0.31 is f32 with glam types. The boundary is crossed
//! here, once, with [`to_parry_pose`] and [`Geometry::to_parry`].

use std::path::{Path, PathBuf};

use nalgebra::{IsometryMatrix3, Point3, UnitQuaternion, Vector3};
use parry3d::math::{Pose, Rot3, Vector};
use parry3d::shape::SharedShape;

use crate::error::RobotError;

/// A shape in its own frame. Cylinders and capsules have their axis along local z (as URDF
/// cylinders do); `length` is the distance between the capsule's two sphere centres.
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    /// A box with full extents `size` (m), centred on the frame.
    Box {
        /// Full extents along x, y, z.
        size: Vector3<f64>,
    },
    /// A cylinder along z, centred on the frame.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Full length (m).
        length: f64,
    },
    /// A capsule along z, centred on the frame.
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Distance between the end-sphere centres (m).
        length: f64,
    },
    /// A sphere centred on the frame.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// The convex hull of a mesh's vertices (scaled), in the frame.
    ConvexMesh {
        /// The file the vertices were read from.
        source: PathBuf,
        /// The hull's vertices (after scaling).
        points: Vec<Point3<f64>>,
    },
    /// The convex hull of a mesh's vertices grown by `radius` (m) in every direction: its
    /// Minkowski sum with a ball, so the shape is everything within `radius` of the hull. A
    /// mesh that carries the robot's safety margin the way its capsules carry theirs
    /// ([`crate::panda_meshes`]: Franka's collision meshes grown by 1 cm).
    RoundedMesh {
        /// Where the vertices came from (a file, or a built-in mesh's name).
        source: PathBuf,
        /// The hull's vertices.
        points: Vec<Point3<f64>>,
        /// The growth (m), positive.
        radius: f64,
    },
    /// The convex hull of points given directly (a scene file's `points`).
    ConvexHull {
        /// The points, in the frame.
        points: Vec<Point3<f64>>,
    },
    /// Several shapes rigidly joined, each at its pose in the frame: a mug, a bowl from
    /// convex pieces. Parts are never compounds themselves (build flat lists; the scene loader
    /// flattens).
    Compound {
        /// `(X_FP, shape)`: each part's pose in the compound's frame and its shape.
        parts: Vec<(IsometryMatrix3<f64>, Geometry)>,
    },
}

impl Geometry {
    /// A short name of the shape kind: `box`, `cylinder`, `capsule`, `sphere`, `mesh`,
    /// `rounded_mesh`, `hull`, `compound`.
    pub fn kind(&self) -> &'static str {
        match self {
            Geometry::Box { .. } => "box",
            Geometry::Cylinder { .. } => "cylinder",
            Geometry::Capsule { .. } => "capsule",
            Geometry::Sphere { .. } => "sphere",
            Geometry::ConvexMesh { .. } => "mesh",
            Geometry::RoundedMesh { .. } => "rounded_mesh",
            Geometry::ConvexHull { .. } => "hull",
            Geometry::Compound { .. } => "compound",
        }
    }

    /// The shape as convex pieces, each at its pose in the shape's frame: itself for a
    /// primitive or hull, its parts for a compound (nested compounds are flattened).
    ///
    /// ```
    /// use astra_robots::Geometry;
    /// use nalgebra::IsometryMatrix3;
    /// let mug = Geometry::Compound { parts: vec![
    ///     (IsometryMatrix3::identity(), Geometry::Cylinder { radius: 0.04, length: 0.1 }),
    ///     (IsometryMatrix3::translation(0.05, 0.0, 0.0), Geometry::Box { size: [0.02, 0.01, 0.06].into() }),
    /// ]};
    /// assert_eq!(mug.convex_parts().len(), 2);
    /// ```
    pub fn convex_parts(&self) -> Vec<(IsometryMatrix3<f64>, &Geometry)> {
        let mut out = Vec::new();
        self.collect_parts(IsometryMatrix3::identity(), &mut out);
        out
    }

    fn collect_parts<'a>(
        &'a self,
        at: IsometryMatrix3<f64>,
        out: &mut Vec<(IsometryMatrix3<f64>, &'a Geometry)>,
    ) {
        match self {
            Geometry::Compound { parts } => {
                for (x, g) in parts {
                    g.collect_parts(at * x, out);
                }
            }
            g => out.push((at, g)),
        }
    }

    /// The shape as a parry3d shape (f32). Returns `None` only for a degenerate mesh hull
    /// (every vertex on one plane or line), which loading rejects, or a rounded mesh whose radius
    /// is not positive.
    ///
    /// ```
    /// use astra_robots::Geometry;
    /// let capsule = Geometry::Capsule { radius: 0.05, length: 0.2 };
    /// let shape = capsule.to_parry().unwrap();
    /// assert!(shape.as_capsule().is_some());
    /// // Cylinders stand along local z, as in URDF.
    /// let can = Geometry::Cylinder { radius: 0.03, length: 0.12 };
    /// let aabb = can.to_parry().unwrap().compute_local_aabb();
    /// assert!((aabb.maxs.z - 0.06).abs() < 1e-6 && (aabb.maxs.y - 0.03).abs() < 1e-6);
    /// ```
    pub fn to_parry(&self) -> Option<SharedShape> {
        Some(match self {
            Geometry::Box { size } => SharedShape::cuboid(
                (size.x / 2.0) as f32,
                (size.y / 2.0) as f32,
                (size.z / 2.0) as f32,
            ),
            Geometry::Cylinder { radius, length } => {
                // parry's cylinders stand along y; ours (URDF's) along z: a quarter turn about x.
                let upright = Pose::from_parts(
                    Vector::ZERO,
                    Rot3::from_rotation_x(std::f32::consts::FRAC_PI_2),
                );
                SharedShape::compound(vec![(
                    upright,
                    SharedShape::cylinder((length / 2.0) as f32, *radius as f32),
                )])
            }
            Geometry::Capsule { radius, length } => {
                SharedShape::capsule_z((length / 2.0) as f32, *radius as f32)
            }
            Geometry::Sphere { radius } => SharedShape::ball(*radius as f32),
            Geometry::ConvexMesh { points, .. } | Geometry::ConvexHull { points } => {
                if is_flat(points) {
                    return None;
                }
                return SharedShape::convex_hull(&to_f32(points));
            }
            Geometry::RoundedMesh { points, radius, .. } => {
                if is_flat(points) || !(radius.is_finite() && *radius > 0.0) {
                    return None;
                }
                return SharedShape::round_convex_hull(&to_f32(points), *radius as f32);
            }
            Geometry::Compound { .. } => return self.compound_to_parry(),
        })
    }

    /// A compound as one flat parry compound of its convex pieces.
    fn compound_to_parry(&self) -> Option<SharedShape> {
        let mut pieces = Vec::new();
        for (x, g) in self.convex_parts() {
            let at = to_parry_pose(&x);
            let shape = g.to_parry()?;
            // A cylinder is itself a one-part compound (rotated upright): take its part,
            // since parry does not nest composite shapes.
            match shape.as_compound() {
                Some(c) => pieces.extend(c.shapes().iter().map(|(p, s)| (at * *p, s.clone()))),
                None => pieces.push((at, shape)),
            }
        }
        if pieces.is_empty() {
            return None;
        }
        Some(SharedShape::compound(pieces))
    }

    /// The radius of the smallest sphere about the frame origin that contains the shape.
    pub fn bounding_radius(&self) -> f64 {
        match self {
            Geometry::Box { size } => (size / 2.0).norm(),
            Geometry::Cylinder { radius, length } => radius.hypot(length / 2.0),
            Geometry::Capsule { radius, length } => radius + length / 2.0,
            Geometry::Sphere { radius } => *radius,
            Geometry::ConvexMesh { points, .. } | Geometry::ConvexHull { points } => {
                points.iter().map(|p| p.coords.norm()).fold(0.0, f64::max)
            }
            Geometry::RoundedMesh { points, radius, .. } => {
                points.iter().map(|p| p.coords.norm()).fold(0.0, f64::max) + radius
            }
            Geometry::Compound { parts } => parts
                .iter()
                .map(|(x, g)| x.translation.vector.norm() + g.bounding_radius())
                .fold(0.0, f64::max),
        }
    }
}

/// Points in parry's single precision.
fn to_f32(points: &[Point3<f64>]) -> Vec<Vector> {
    points
        .iter()
        .map(|p| Vector::new(p.x as f32, p.y as f32, p.z as f32))
        .collect()
}

/// The same hull with another border: `shape`, a rounded convex hull (the parry shape of a
/// [`Geometry::RoundedMesh`]), with its border radius set to `border` (m), or the bare hull
/// when `border` is at most 1 µm (so also when a margin taken off leaves nothing). `None` for
/// any other shape. The physics builds the arm's colliders with it (the hull without the
/// safety margin) and the collision checker the arm's shapes against itself
/// (`astra_control::collision::SELF_BORDER_M`).
pub fn rounded_hull_with_border(shape: &SharedShape, border: f64) -> Option<SharedShape> {
    let r = shape.as_round_convex_polyhedron()?;
    Some(if border > 1e-6 {
        SharedShape::new(parry3d::shape::RoundShape {
            inner_shape: r.inner_shape.clone(),
            border_radius: border as f32,
        })
    } else {
        SharedShape::new(r.inner_shape.clone())
    })
}

/// The mean of `points` and their covariance (about the mean, divided by their number); zeros
/// of none.
pub fn mean_and_covariance(points: &[Point3<f64>]) -> (Vector3<f64>, nalgebra::Matrix3<f64>) {
    if points.is_empty() {
        return (Vector3::zeros(), nalgebra::Matrix3::zeros());
    }
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let cov = points.iter().fold(nalgebra::Matrix3::zeros(), |a, p| {
        let d = p.coords - mean;
        a + d * d.transpose()
    }) / n;
    (mean, cov)
}

/// Whether the points lie (numerically) on a plane or a line: their covariance has a
/// vanishing eigenvalue, so their convex hull has no volume.
fn is_flat(points: &[Point3<f64>]) -> bool {
    if points.len() < 4 {
        return true;
    }
    let (_, cov) = mean_and_covariance(points);
    let eig = cov.symmetric_eigenvalues();
    let (min, max) = (eig.min(), eig.max());
    max <= 0.0 || min <= 1e-12 * max
}

/// Converts an f64 pose to parry3d's f32 pose.
///
/// ```
/// use nalgebra::{IsometryMatrix3, Vector3};
/// let x = IsometryMatrix3::translation(0.1, 0.2, 0.3);
/// let p = astra_robots::geometry::to_parry_pose(&x);
/// assert!((p.translation.y - 0.2).abs() < 1e-7);
/// ```
pub fn to_parry_pose(x: &IsometryMatrix3<f64>) -> Pose {
    let q = UnitQuaternion::from_rotation_matrix(&x.rotation);
    let t = x.translation.vector;
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rot3::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

/// Reads the vertices of an STL (binary or ASCII) or Wavefront OBJ mesh, multiplied by `scale`.
/// Other formats (COLLADA `.dae`, ...) give [`RobotError::InvalidMesh`].
pub fn read_mesh_vertices(
    path: &Path,
    scale: Vector3<f64>,
) -> Result<Vec<Point3<f64>>, RobotError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let bytes =
        astra_fs::read_bytes(path, astra_fs::MAX_DATA_BYTES).map_err(|reason| RobotError::Io {
            path: path.to_path_buf(),
            reason,
        })?;
    let invalid = |reason: String| RobotError::InvalidMesh {
        path: path.to_path_buf(),
        reason,
    };
    let raw = match ext.as_str() {
        "stl" => parse_stl(&bytes).map_err(invalid)?,
        "obj" => parse_obj(&bytes).map_err(invalid)?,
        other => {
            return Err(invalid(format!(
                "unsupported mesh format `.{other}` (collision meshes must be STL or OBJ)"
            )));
        }
    };
    if raw.is_empty() {
        return Err(RobotError::InvalidMesh {
            path: path.to_path_buf(),
            reason: "the mesh has no vertices".into(),
        });
    }
    Ok(raw
        .into_iter()
        .map(|p| Point3::new(p[0] * scale.x, p[1] * scale.y, p[2] * scale.z))
        .collect())
}

pub(crate) fn parse_stl(bytes: &[u8]) -> Result<Vec<[f64; 3]>, String> {
    // A binary STL is an 80-byte header, a u32 triangle count and 50 bytes per triangle. ASCII
    // STL starts with "solid" but so do some binary files: decide by the size first.
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if n.checked_mul(50).and_then(|b| b.checked_add(84)) == Some(bytes.len()) {
            let mut pts = Vec::with_capacity(3 * n);
            for t in 0..n {
                let base = 84 + 50 * t + 12; // skip the normal
                for v in 0..3 {
                    let mut p = [0.0f64; 3];
                    for (c, slot) in p.iter_mut().enumerate() {
                        let o = base + 12 * v + 4 * c;
                        let f = f32::from_le_bytes([
                            bytes[o],
                            bytes[o + 1],
                            bytes[o + 2],
                            bytes[o + 3],
                        ]);
                        if !f.is_finite() {
                            return Err(format!("triangle {t} has a non-finite coordinate"));
                        }
                        *slot = f as f64;
                    }
                    pts.push(p);
                }
            }
            return Ok(pts);
        }
    }
    let text = std::str::from_utf8(bytes).map_err(|_| {
        "neither a binary STL (size does not match the triangle count) nor ASCII".to_string()
    })?;
    if !text.trim_start().starts_with("solid") {
        return Err("not an STL file: ASCII STL must start with `solid`".into());
    }
    vertex_lines(text, "vertex")
}

fn parse_obj(bytes: &[u8]) -> Result<Vec<[f64; 3]>, String> {
    let text = std::str::from_utf8(bytes).map_err(|_| "OBJ file is not UTF-8 text".to_string())?;
    vertex_lines(text, "v")
}

/// The `x y z` of every line that starts with `keyword` (ASCII STL `vertex`, OBJ `v`).
fn vertex_lines(text: &str, keyword: &str) -> Result<Vec<[f64; 3]>, String> {
    let mut pts = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        if it.next() == Some(keyword) {
            let p = parse_xyz(&mut it)
                .ok_or_else(|| format!("line {}: bad vertex `{}`", lineno + 1, line.trim()))?;
            pts.push(p);
        }
    }
    Ok(pts)
}

fn parse_xyz<'a>(it: &mut impl Iterator<Item = &'a str>) -> Option<[f64; 3]> {
    let mut p = [0.0; 3];
    for slot in &mut p {
        let v: f64 = it.next()?.parse().ok()?;
        if !v.is_finite() {
            return None;
        }
        *slot = v;
    }
    Some(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_and_ascii_stl_agree() {
        // One triangle.
        let tri = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        let mut bin = vec![0u8; 80];
        bin.extend_from_slice(&1u32.to_le_bytes());
        bin.extend_from_slice(&[0u8; 12]);
        for v in tri {
            for c in v {
                bin.extend_from_slice(&c.to_le_bytes());
            }
        }
        bin.extend_from_slice(&[0u8; 2]);
        let a = parse_stl(&bin).unwrap();
        let ascii = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 2 0\nendloop\nendfacet\nendsolid t\n";
        let b = parse_stl(ascii.as_bytes()).unwrap();
        assert_eq!(a, b);
        assert_eq!(a[2], [0.0, 2.0, 0.0]);
    }

    #[test]
    fn another_border_keeps_the_hull_and_changes_only_the_border() {
        // A unit cube's corners grown by 1 cm: the point 1.5 cm beyond a face is outside it,
        // inside it with a 2 cm border, and 5 mm beyond the face is outside the bare hull.
        let corners: Vec<Point3<f64>> = (0..8)
            .map(|i| Point3::new((i & 1) as f64, (i >> 1 & 1) as f64, (i >> 2 & 1) as f64))
            .collect();
        let g = Geometry::RoundedMesh {
            source: "cube".into(),
            points: corners,
            radius: 0.01,
        };
        let round = g.to_parry().unwrap();
        let inside = |s: &SharedShape, d: f32| {
            let p = parry3d::math::Vector::new(1.0 + d, 0.5, 0.5);
            s.contains_local_point(p)
        };
        assert!(inside(&round, 0.009) && !inside(&round, 0.015));
        let wider = rounded_hull_with_border(&round, 0.02).unwrap();
        assert!(inside(&wider, 0.015) && !inside(&wider, 0.025));
        let bare = rounded_hull_with_border(&round, 0.0).unwrap();
        assert!(bare.as_convex_polyhedron().is_some());
        assert!(inside(&bare, -0.001) && !inside(&bare, 0.005));
        assert!(rounded_hull_with_border(&SharedShape::ball(0.1), 0.01).is_none());
    }

    #[test]
    fn bad_vertex_is_reported_with_line() {
        let err = parse_obj(b"v 0 0 0\nv 1 nan 0\n").unwrap_err();
        assert!(err.contains("line 2"), "{err}");
    }
}
