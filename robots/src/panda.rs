//! The built-in Franka Emika Panda with the Franka Hand, embedded in the binary so that
//! everything works from any directory. The files are `robots/franka_panda/panda.urdf` and its
//! sidecar `panda.toml`; their header comments give the sources of every number.

use std::sync::OnceLock;

use nalgebra::{IsometryMatrix3, Point3};
use parry3d::math::Vector;
use parry3d::shape::ConvexPolyhedron;

use crate::geometry::{Geometry, parse_stl};
use crate::model::{CollisionShape, RobotModel};
use crate::urdf::load;

/// The Panda URDF text.
pub const PANDA_URDF: &str = include_str!("../franka_panda/panda.urdf");
/// The Panda sidecar text.
pub const PANDA_SIDECAR: &str = include_str!("../franka_panda/panda.toml");

/// The built-in Panda model: 7 arm joints plus the left finger (the right finger mimics it),
/// so configurations have 8 values; TCP `panda_hand_tcp`; named configurations `ready`,
/// `extended`, `ready_open`.
///
/// ```
/// let panda = astra_robots::panda();
/// assert_eq!(panda.nq(), 8);
/// assert_eq!(panda.dof_limits(0).jerk, Some(7500.0));
/// ```
pub fn panda() -> RobotModel {
    static MODEL: OnceLock<RobotModel> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            load(
                PANDA_URDF,
                "built-in panda.urdf",
                None,
                Some(("built-in panda.toml".into(), PANDA_SIDECAR.into())),
                &[],
            )
            .unwrap_or_else(|e| panic!("the embedded Panda description is invalid: {e}"))
        })
        .clone()
}

/// Franka's own collision meshes of the Panda (`robots/franka_panda/collision/`, from
/// `franka_description`, Apache-2.0), each in its link's frame: link, file.
const PANDA_MESHES: [(&str, &str, &[u8]); 9] = [
    (
        "panda_link0",
        "link0.stl",
        include_bytes!("../franka_panda/collision/link0.stl"),
    ),
    (
        "panda_link1",
        "link1.stl",
        include_bytes!("../franka_panda/collision/link1.stl"),
    ),
    (
        "panda_link2",
        "link2.stl",
        include_bytes!("../franka_panda/collision/link2.stl"),
    ),
    (
        "panda_link3",
        "link3.stl",
        include_bytes!("../franka_panda/collision/link3.stl"),
    ),
    (
        "panda_link4",
        "link4.stl",
        include_bytes!("../franka_panda/collision/link4.stl"),
    ),
    (
        "panda_link5",
        "link5.stl",
        include_bytes!("../franka_panda/collision/link5.stl"),
    ),
    (
        "panda_link6",
        "link6.stl",
        include_bytes!("../franka_panda/collision/link6.stl"),
    ),
    (
        "panda_link7",
        "link7.stl",
        include_bytes!("../franka_panda/collision/link7.stl"),
    ),
    (
        "panda_hand",
        "hand.stl",
        include_bytes!("../franka_panda/collision/hand.stl"),
    ),
];

/// The built-in Panda with Franka's own collision meshes in place of the capsules of links 0-7
/// and the hand: each link's shape is the convex hull of its mesh grown by the model's
/// [`RobotModel::safety_margin`] (1 cm, [`Geometry::RoundedMesh`]), so a checker that keeps
/// these shapes clear keeps the real arm's surface a margin clear, with no protrusion (the
/// capsules of [`panda`] leave up to 6 cm of the meshes outside them,
/// `robots/tests/collision_meshes.rs`). The fingers keep their boxes; joints, limits, the TCP,
/// the named configurations, the allowed pairs (no pair of the hulls touches in most
/// configurations) and the visual shapes are [`panda`]'s. Slower to check than the
/// capsules (`astra_control`'s checker tests each hull's enclosing capsule on the exact f64
/// paths first, then parry's GJK where that capsule meets the other shape).
///
/// ```
/// let meshes = astra_robots::panda_meshes();
/// let arm = meshes.link_id("panda_link5").unwrap();
/// let shapes: Vec<_> = meshes.collision_shapes().iter().filter(|c| c.link == arm).collect();
/// assert_eq!(shapes.len(), 1);
/// assert_eq!(shapes[0].geometry.kind(), "rounded_mesh");
/// ```
pub fn panda_meshes() -> RobotModel {
    static MODEL: OnceLock<RobotModel> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            with_meshes(panda())
                .unwrap_or_else(|e| panic!("the embedded Panda meshes are invalid: {e}"))
        })
        .clone()
}

fn with_meshes(mut model: RobotModel) -> Result<RobotModel, String> {
    let margin = model.safety_margin();
    for (link_name, file, bytes) in PANDA_MESHES {
        let link = model.link_id(link_name).map_err(|e| e.to_string())?;
        let raw = parse_stl(bytes).map_err(|e| format!("{file}: {e}"))?;
        let pts: Vec<Vector> = raw
            .iter()
            .map(|p| Vector::new(p[0] as f32, p[1] as f32, p[2] as f32))
            .collect();
        let hull = ConvexPolyhedron::from_convex_hull(&pts)
            .ok_or_else(|| format!("{file}: no 3D convex hull"))?;
        let geometry = Geometry::RoundedMesh {
            source: format!("built-in franka_panda/collision/{file}").into(),
            points: hull
                .points()
                .iter()
                .map(|p| Point3::new(p.x as f64, p.y as f64, p.z as f64))
                .collect(),
            radius: margin,
        };
        let shape = geometry
            .to_parry()
            .ok_or_else(|| format!("{file}: no rounded hull"))?;
        let at = model
            .collisions
            .iter()
            .position(|c| c.link == link)
            .unwrap_or(model.collisions.len());
        model.collisions.retain(|c| c.link != link);
        model.collisions.insert(
            at.min(model.collisions.len()),
            CollisionShape {
                name: Some(format!("{link_name}_mesh")),
                link,
                origin: IsometryMatrix3::identity(),
                geometry,
                shape,
            },
        );
    }
    model.source = "built-in panda with Franka's collision meshes".into();
    Ok(model)
}
