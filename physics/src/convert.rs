//! Conversions between the workspace's f64 nalgebra types and rapier's f32 ones.

use astra_robots::geometry::to_parry_pose;
use nalgebra::{IsometryMatrix3, Translation3, Vector3};
use rapier3d::prelude::{Pose, Vector};

/// A pose as rapier's.
pub(crate) fn iso(x: &IsometryMatrix3<f64>) -> Pose {
    to_parry_pose(x)
}

/// A vector as rapier's.
pub(crate) fn vec3(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A rapier pose as the workspace's.
pub(crate) fn from_pose(p: &Pose) -> IsometryMatrix3<f64> {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        p.rotation.w as f64,
        p.rotation.x as f64,
        p.rotation.y as f64,
        p.rotation.z as f64,
    ));
    IsometryMatrix3::from_parts(
        Translation3::new(
            p.translation.x as f64,
            p.translation.y as f64,
            p.translation.z as f64,
        ),
        q.to_rotation_matrix(),
    )
}
