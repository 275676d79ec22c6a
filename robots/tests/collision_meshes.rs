//! How well the Panda's collision capsules cover the real arm: Franka's own collision meshes
//! (`robots/franka_panda/collision/`, from `franka_description`) against the capsules of
//! `panda.urdf`, vertex by vertex, over seeded random configurations.
//!
//! For every vertex of a link's mesh, placed by forward kinematics, the distance outside the
//! union of the robot's collision shapes before their inflation (the arm capsules' radii less
//! the sidecar's `safety_margin`; 0 inside). Its maximum over vertices and configurations, the
//! mesh's protrusion, is how far the real arm reaches past those shapes: a motion the checker
//! passes keeps them `safety_margin − 2.5 mm` (the motion check's resolution) = 7.5 mm clear,
//! so the real arm `7.5 mm − protrusion`. The measured protrusions are in README ("The
//! collision checker") and BENCHMARKS.md; this test fails when any grows past them (a shrunk
//! capsule, a moved origin).

use std::path::Path;

use astra_robots::geometry::{read_mesh_vertices, to_parry_pose};
use astra_robots::{Geometry, KinematicsData, forward_kinematics};
use nalgebra::{Point3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::shape::SharedShape;
use rand::{Rng, SeedableRng};

/// The largest protrusion (m) each mesh may have: what this test measured (2026-12-17, 300
/// configurations), rounded up to the next 0.5 mm.
const ALLOWED: [(&str, f64); 8] = [
    ("panda_link1", 0.0100),
    ("panda_link2", 0.0100),
    ("panda_link3", 0.0),
    ("panda_link4", 0.0010),
    ("panda_link5", 0.0130),
    ("panda_link6", 0.0155),
    ("panda_link7", 0.0080),
    ("panda_hand", 0.0180),
];

#[test]
fn the_capsules_cover_franka_collision_meshes_within_the_measured_protrusion() {
    let panda = astra_robots::panda();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("franka_panda/collision");
    let meshes: Vec<(&str, Vec<Point3<f64>>)> = ALLOWED
        .iter()
        .map(|(link, _)| {
            let file = link.trim_start_matches("panda_").to_string() + ".stl";
            let v = read_mesh_vertices(&dir.join(&file), Vector3::repeat(1.0))
                .unwrap_or_else(|e| panic!("{file}: {e}"));
            (*link, v)
        })
        .collect();
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let mut configurations = vec![panda.configuration("ready").unwrap().to_vec()];
    for _ in 0..299 {
        configurations.push(
            (0..panda.nq())
                .map(|d| rng.random_range(lo[d]..=hi[d]))
                .collect(),
        );
    }
    let mut data = KinematicsData::new(&panda);
    let mut worst = vec![f64::NEG_INFINITY; meshes.len()];
    for q in &configurations {
        forward_kinematics(&panda, &mut data, q).unwrap();
        // The arm's capsules as they were before the inflation; the finger boxes as they are.
        let margin = panda.safety_margin();
        let shapes: Vec<(Pose, SharedShape)> = panda
            .collision_shapes()
            .iter()
            .map(|c| {
                let shape = match c.geometry {
                    Geometry::Capsule { radius, length } => {
                        SharedShape::capsule_z((length / 2.0) as f32, (radius - margin) as f32)
                    }
                    _ => c.shape.clone(),
                };
                (to_parry_pose(&(data.pose(c.link) * c.origin)), shape)
            })
            .collect();
        for (k, (link, vertices)) in meshes.iter().enumerate() {
            let x = data.pose(panda.link_id(link).unwrap());
            for v in vertices {
                let w = x * v;
                let p = Vector::new(w.x as f32, w.y as f32, w.z as f32);
                let outside = shapes
                    .iter()
                    .map(|(pose, shape)| shape.distance_to_point(pose, p, true))
                    .fold(f32::INFINITY, f32::min);
                worst[k] = worst[k].max(f64::from(outside));
            }
        }
    }
    let report: Vec<String> = meshes
        .iter()
        .zip(&worst)
        .map(|((link, _), w)| format!("{link} {:.1} mm", 1000.0 * w))
        .collect();
    println!(
        "protrusion past the uninflated shapes: {}",
        report.join(", ")
    );
    for ((link, allowed), w) in ALLOWED.iter().zip(&worst) {
        assert!(
            *w <= allowed + 1e-6,
            "{link}: its mesh reaches {:.2} mm past the capsules (allowed {:.1} mm): {}",
            1000.0 * w,
            1000.0 * allowed,
            report.join(", ")
        );
    }
}
