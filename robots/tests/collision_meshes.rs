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
use parry3d::shape::{ConvexPolyhedron, SharedShape};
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
                let shape = match &c.geometry {
                    Geometry::Capsule { radius, length } => {
                        SharedShape::capsule_z((length / 2.0) as f32, (radius - margin) as f32)
                    }
                    // A grown hull less the margin: the hull itself.
                    Geometry::RoundedMesh { points, radius, .. } => {
                        let pts: Vec<Vector> = points
                            .iter()
                            .map(|p| Vector::new(p.x as f32, p.y as f32, p.z as f32))
                            .collect();
                        if radius - margin > 1e-9 {
                            SharedShape::round_convex_hull(&pts, (radius - margin) as f32)
                        } else {
                            SharedShape::convex_hull(&pts)
                        }
                        .unwrap()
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

/// `ready` and `n - 1` seeded random configurations.
fn configurations(panda: &RobotModel, n: usize) -> Vec<Vec<f64>> {
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let mut configurations = vec![panda.configuration("ready").unwrap().to_vec()];
    for _ in 1..n {
        configurations.push(
            (0..panda.nq())
                .map(|d| rng.random_range(lo[d]..=hi[d]))
                .collect(),
        );
    }
    configurations
}

#[test]
fn the_capsules_cover_franka_collision_meshes_within_the_measured_protrusion() {
    let panda = astra_robots::panda();
    let configurations = configurations(&panda, 100);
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

/// How far (m) `p` lies outside the convex polyhedron `hull` (its faces' planes; ≤ 0 inside):
/// exact inside and on faces, a lower bound of the distance outside. Not parry's point
/// projection: on these hulls its GJK puts some of their own vertices 12 mm outside.
fn outside_hull(hull: &ConvexPolyhedron, p: Vector) -> f32 {
    hull.faces()
        .iter()
        .map(|f| {
            let v = hull.points()
                [hull.vertices_adj_to_face()[f.first_vertex_or_edge as usize] as usize];
            f.normal.dot(p - v)
        })
        .fold(f32::NEG_INFINITY, f32::max)
}

/// The mesh model (`panda_meshes`) covers the meshes read from the repository's files by
/// construction: every point of a link's surface (vertices and the 5 mm grid) inside its hull,
/// which is grown by the margin, so a checker that keeps those shapes clear keeps the real
/// arm `safety_margin` clear (less the motion check's resolution). Fails if a built-in mesh
/// sits on the wrong link or in the wrong frame, or the growth is lost.
#[test]
fn the_mesh_model_covers_franka_collision_meshes_with_no_protrusion() {
    let model = astra_robots::panda_meshes();
    let margin = model.safety_margin();
    assert!((margin - 0.01).abs() < 1e-12);
    for (link, points) in meshes(&model, true) {
        let name = &model.link(link).name;
        let shapes: Vec<_> = model
            .collision_shapes()
            .iter()
            .filter(|c| c.link == link)
            .collect();
        assert_eq!(shapes.len(), 1, "{name}");
        assert_eq!(
            shapes[0].origin,
            nalgebra::IsometryMatrix3::identity(),
            "{name}"
        );
        let Geometry::RoundedMesh { radius, .. } = shapes[0].geometry else {
            panic!("{name}: {}", shapes[0].geometry.kind());
        };
        assert_eq!(radius, margin, "{name}");
        let round = shapes[0]
            .shape
            .as_round_convex_polyhedron()
            .expect("a rounded hull");
        assert!(
            (f64::from(round.border_radius) - margin).abs() < 1e-7,
            "{name}"
        );
        let worst = points
            .iter()
            .map(|p| {
                outside_hull(
                    &round.inner_shape,
                    Vector::new(p.x as f32, p.y as f32, p.z as f32),
                )
            })
            .fold(f32::NEG_INFINITY, f32::max);
        assert!(
            f64::from(worst) <= TOLERANCE,
            "{name}: a point {:.3} mm outside",
            1000.0 * worst
        );
    }
}

/// For every pair of links the mesh model checks (not in its allowed pairs), the share of
/// `configurations` in which their shapes intersect.
fn self_contacts(model: &RobotModel, configurations: &[Vec<f64>]) -> Vec<(String, String, f64)> {
    let mut data = KinematicsData::new(model);
    let shapes = model.collision_shapes();
    let mut pairs: Vec<(LinkId, LinkId, usize)> = Vec::new();
    for (i, a) in shapes.iter().enumerate() {
        for b in &shapes[i + 1..] {
            if a.link != b.link
                && !model.is_collision_allowed(a.link, b.link)
                && !pairs.iter().any(|p| (p.0, p.1) == (a.link, b.link))
            {
                pairs.push((a.link, b.link, 0));
            }
        }
    }
    for q in configurations {
        forward_kinematics(model, &mut data, q).unwrap();
        for p in pairs.iter_mut() {
            let touch = shapes.iter().filter(|c| c.link == p.0).any(|a| {
                shapes.iter().filter(|c| c.link == p.1).any(|b| {
                    parry3d::query::intersection_test(
                        &to_parry_pose(&(data.pose(a.link) * a.origin)),
                        a.shape.as_ref(),
                        &to_parry_pose(&(data.pose(b.link) * b.origin)),
                        b.shape.as_ref(),
                    )
                    .unwrap()
                    .intersecting
                })
            });
            p.2 += usize::from(touch);
        }
    }
    pairs
        .into_iter()
        .map(|(a, b, n)| {
            (
                model.link(a).name.clone(),
                model.link(b).name.clone(),
                n as f64 / configurations.len() as f64,
            )
        })
        .collect()
}

/// The mesh model needs no allowed pair beyond the capsules' (links joined by a joint, the
/// fingers, link1/link3): the named configurations are free, and no pair it checks touches in
/// most configurations (measured over 2000: link5/link7 22 %, link5/hand 14 %, the rest under
/// 2 %; the capsules 3 % and 6 %: the hull of link 5 holds its elbow housing).
#[test]
fn the_mesh_model_is_free_of_itself_where_the_arm_can_be() {
    let model = astra_robots::panda_meshes();
    for name in ["ready", "extended", "ready_open"] {
        let q = model.configuration(name).unwrap().to_vec();
        let hit: Vec<_> = self_contacts(&model, &[q])
            .into_iter()
            .filter(|p| p.2 > 0.0)
            .collect();
        assert!(hit.is_empty(), "{name}: {hit:?}");
    }
    let mut c = self_contacts(&model, &configurations(&model, 500));
    c.sort_by(|a, b| b.2.total_cmp(&a.2));
    println!("self contacts of the mesh model over 500 configurations: {c:?}");
    assert!(c[0].2 < 0.4, "{c:?}");
}
