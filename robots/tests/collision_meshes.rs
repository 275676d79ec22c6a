//! How well the Panda's collision capsules cover the real arm: Franka's own collision meshes
//! (`robots/franka_panda/collision/`, from `franka_description`) against the capsules of
//! `panda.urdf`, vertex by vertex, over seeded random configurations.
//!
//! For every point of a link's mesh (its vertices and a 5 mm grid on each of its triangles),
//! placed by forward kinematics, the distance outside the union of the collision shapes of
//! that link and of its kinematic neighbours (the links one movable joint away, and those
//! rigidly fixed to either), with the arm capsules as they were before their inflation (radii
//! less the sidecar's `safety_margin`; 0 inside). Neighbours only: a far link's capsule that
//! happens to cover a point in a folded configuration covers nothing in the next one. Its
//! maximum over points and configurations, the mesh's protrusion, is how far the real arm
//! reaches past those shapes: a motion the checker passes keeps them `safety_margin − 2.5 mm`
//! (the motion check's resolution) = 7.5 mm clear, so the real arm `7.5 mm − protrusion`. The
//! measured protrusions are in README ("The collision checker") and BENCHMARKS.md; this test
//! fails when any grows past them (a shrunk capsule, a moved origin). The base (link 0) is
//! left out: it never moves and stands on the table.

use std::collections::BTreeSet;
use std::path::Path;

use astra_robots::geometry::{read_mesh_vertices, to_parry_pose};
use astra_robots::{Geometry, KinematicsData, LinkId, RobotModel, forward_kinematics};
use nalgebra::{Point3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::shape::SharedShape;
use rand::{Rng, SeedableRng};

/// The links whose meshes are measured.
const LINKS: [&str; 8] = [
    "panda_link1",
    "panda_link2",
    "panda_link3",
    "panda_link4",
    "panda_link5",
    "panda_link6",
    "panda_link7",
    "panda_hand",
];

/// How far (m) a point may lie outside its allowance: parry's f32 distances, not a slack.
const TOLERANCE: f64 = 1e-5;
/// The largest distance (m) between neighbouring surface samples of a triangle.
const SPACING: f64 = 0.005;

/// The links rigidly fixed to `link` (through fixed joints, either way), itself included.
fn rigid_group(model: &RobotModel, link: LinkId) -> BTreeSet<LinkId> {
    let mut group = BTreeSet::from([link]);
    let mut todo = vec![link];
    while let Some(l) = todo.pop() {
        let mut next = Vec::new();
        if let Some(j) = model.link(l).parent_joint
            && !model.joint(j).kind.is_movable()
        {
            next.push(model.joint(j).parent);
        }
        for &j in &model.link(l).child_joints {
            if !model.joint(j).kind.is_movable() {
                next.push(model.joint(j).child);
            }
        }
        for n in next {
            if group.insert(n) {
                todo.push(n);
            }
        }
    }
    group
}

/// `link`'s rigid group and the rigid groups one movable joint away from it.
fn neighbours(model: &RobotModel, link: LinkId) -> BTreeSet<LinkId> {
    let group = rigid_group(model, link);
    let mut out = group.clone();
    for &l in &group {
        if let Some(j) = model.link(l).parent_joint
            && model.joint(j).kind.is_movable()
        {
            out.extend(rigid_group(model, model.joint(j).parent));
        }
        for &j in &model.link(l).child_joints {
            if model.joint(j).kind.is_movable() {
                out.extend(rigid_group(model, model.joint(j).child));
            }
        }
    }
    out
}

/// Each measured link's protrusion (m) over `configurations`.
fn protrusions(
    panda: &RobotModel,
    meshes: &[(LinkId, Vec<Point3<f64>>)],
    configurations: &[Vec<f64>],
) -> Vec<f64> {
    let margin = panda.safety_margin();
    let near: Vec<BTreeSet<LinkId>> = meshes.iter().map(|(l, _)| neighbours(panda, *l)).collect();
    let mut data = KinematicsData::new(panda);
    let mut worst = vec![f64::NEG_INFINITY; meshes.len()];
    for q in configurations {
        forward_kinematics(panda, &mut data, q).unwrap();
        // The arm's capsules as they were before the inflation; the finger boxes as they are.
        let shapes: Vec<(LinkId, Pose, SharedShape)> = panda
            .collision_shapes()
            .iter()
            .map(|c| {
                let shape = match c.geometry {
                    Geometry::Capsule { radius, length } => {
                        SharedShape::capsule_z((length / 2.0) as f32, (radius - margin) as f32)
                    }
                    _ => c.shape.clone(),
                };
                (
                    c.link,
                    to_parry_pose(&(data.pose(c.link) * c.origin)),
                    shape,
                )
            })
            .collect();
        for (k, (link, vertices)) in meshes.iter().enumerate() {
            let x = data.pose(*link);
            for v in vertices {
                let w = x * v;
                let p = Vector::new(w.x as f32, w.y as f32, w.z as f32);
                let outside = shapes
                    .iter()
                    .filter(|(l, _, _)| near[k].contains(l))
                    .map(|(_, pose, shape)| shape.distance_to_point(pose, p, true))
                    .fold(f32::INFINITY, f32::min);
                worst[k] = worst[k].max(f64::from(outside));
            }
        }
    }
    worst
}

/// Points on each measured link's mesh (its frame): every vertex, or (`surface`) also a
/// barycentric grid on every triangle with neighbours at most [`SPACING`] apart. The meshes'
/// triangles are long (up to 28 cm, from one joint housing to the next), so their vertices
/// alone miss most of a link's side.
fn meshes(panda: &RobotModel, surface: bool) -> Vec<(LinkId, Vec<Point3<f64>>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("franka_panda/collision");
    LINKS
        .iter()
        .map(|link| {
            let file = link.trim_start_matches("panda_").to_string() + ".stl";
            // An STL's vertices come three per triangle, in order.
            let v = read_mesh_vertices(&dir.join(&file), Vector3::repeat(1.0))
                .unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(v.len() % 3, 0, "{file}");
            let mut points = v.clone();
            if surface {
                for t in v.chunks(3) {
                    let longest = [(0, 1), (1, 2), (2, 0)]
                        .iter()
                        .map(|&(i, j)| (t[i] - t[j]).norm())
                        .fold(0.0, f64::max);
                    let n = (longest / SPACING).ceil().max(1.0) as usize;
                    for i in 0..=n {
                        for j in 0..=n - i {
                            let (a, b) = (i as f64 / n as f64, j as f64 / n as f64);
                            points.push(Point3::from(
                                t[0].coords * a + t[1].coords * b + t[2].coords * (1.0 - a - b),
                            ));
                        }
                    }
                }
            }
            (panda.link_id(link).unwrap(), points)
        })
        .collect()
}

fn report(worst: &[f64]) -> String {
    LINKS
        .iter()
        .zip(worst)
        .map(|(link, w)| format!("{link} {:.2} mm", 1000.0 * w))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The largest protrusion (m) of each link's mesh surface: what this test measured
/// (2026-12-24, 100 configurations), rounded up to the next 0.5 mm. Vertices alone reach
/// much less far out (the second number printed; BENCHMARKS.md has both).
const ALLOWED: [f64; 8] = [
    0.0370, 0.0375, 0.0300, 0.0305, 0.0615, 0.0245, 0.0150, 0.0180,
];

#[test]
fn the_capsules_cover_franka_collision_meshes_within_the_measured_protrusion() {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let mut configurations = vec![panda.configuration("ready").unwrap().to_vec()];
    for _ in 0..99 {
        configurations.push(
            (0..panda.nq())
                .map(|d| rng.random_range(lo[d]..=hi[d]))
                .collect(),
        );
    }
    let vertices = protrusions(&panda, &meshes(&panda, false), &configurations);
    let surface = protrusions(&panda, &meshes(&panda, true), &configurations);
    println!(
        "protrusion past the uninflated shapes, mesh surface: {}",
        report(&surface)
    );
    println!(
        "protrusion past the uninflated shapes, vertices only: {}",
        report(&vertices)
    );
    for ((link, allowed), w) in LINKS.iter().zip(ALLOWED).zip(&surface) {
        assert!(
            *w <= allowed + TOLERANCE,
            "{link}: its mesh reaches {:.2} mm past the capsules (allowed {:.1} mm): {}",
            1000.0 * w,
            1000.0 * allowed,
            report(&surface)
        );
    }
}
