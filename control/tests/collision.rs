//! Collision checker: correctness against brute force and analytic distances, attachments,
//! the motion-check displacement bound.

mod common;
use common::*;

use astra_control::{Body, CollisionChecker, Scene};
use astra_robots::geometry::to_parry_pose;
use astra_robots::{KinematicsData, RobotModel, forward_kinematics, frame_pose};
use nalgebra::Vector3;
use proptest::prelude::*;

/// Whether two placed parry shapes intersect (parry's exact test).
fn touch(
    pa: &parry3d::math::Pose,
    a: &dyn parry3d::shape::Shape,
    pb: &parry3d::math::Pose,
    b: &dyn parry3d::shape::Shape,
) -> bool {
    parry3d::query::intersection_test(pa, a, pb, b)
        .unwrap()
        .intersecting
}

/// Whether some joint moves the shape's link (shapes fixed to the base are not checked
/// against the fixed scene).
fn moves(model: &RobotModel, s: &astra_robots::CollisionShape) -> bool {
    let root = &model.link(model.root()).name;
    !model
        .chain(root, &model.link(s.link).name)
        .unwrap()
        .dofs
        .is_empty()
}

/// Brute force: every moving robot shape against every scene body, every non-allowed shape pair,
/// exact parry tests, no bounds. Returns the colliding pairs by name (sorted within a pair),
/// each once.
fn brute_force(model: &RobotModel, scene: &Scene, q: &[f64]) -> Vec<(String, String)> {
    let mut kin = KinematicsData::new(model);
    forward_kinematics(model, &mut kin, q).unwrap();
    let shapes = model.collision_shapes();
    let pose = |s: &astra_robots::CollisionShape| to_parry_pose(&(kin.pose(s.link) * s.origin));
    let mut hits = Vec::new();
    let mut hit = |a: &str, b: &str| {
        let pair = ordered(a, b);
        if !hits.contains(&pair) {
            hits.push(pair);
        }
    };
    for s in shapes {
        // Shapes fixed to the base are not checked against the (fixed) scene.
        if !moves(model, s) {
            continue;
        }
        for b in scene.bodies() {
            if touch(
                &pose(s),
                s.shape.as_ref(),
                &to_parry_pose(&b.pose),
                b.shape.as_ref(),
            ) {
                hit(&model.link(s.link).name, &b.name);
            }
        }
    }
    for (i, a) in shapes.iter().enumerate() {
        for b in &shapes[i + 1..] {
            if model.is_collision_allowed(a.link, b.link) {
                continue;
            }
            if touch(&pose(a), a.shape.as_ref(), &pose(b), b.shape.as_ref()) {
                hit(&model.link(a.link).name, &model.link(b.link).name);
            }
        }
    }
    hits
}

fn ordered(a: &str, b: &str) -> (String, String) {
    if a <= b {
        (a.to_string(), b.to_string())
    } else {
        (b.to_string(), a.to_string())
    }
}

#[test]
fn example_scenes_load_and_ready_is_free() {
    let panda = astra_robots::panda();
    for name in ["tabletop.toml", "shelf.toml", "wall.toml", "clutter.toml"] {
        let scene = Scene::from_file(scenes_dir().join(name)).unwrap();
        let checker = CollisionChecker::new(&panda, &scene);
        let mut data = checker.data();
        let ready = panda.configuration("ready").unwrap();
        assert_eq!(
            checker.first_collision(&mut data, ready).unwrap(),
            None,
            "{name}"
        );
    }
    let tabletop = Scene::from_file(scenes_dir().join("tabletop.toml")).unwrap();
    // Table, bin (one body of five boxes), four objects.
    assert_eq!(tabletop.bodies().count(), 6);
    let clutter = Scene::from_file(scenes_dir().join("clutter.toml")).unwrap();
    assert_eq!(clutter.objects.len(), 10);
    assert_eq!(tabletop.robot_start.as_deref(), Some("ready"));
}

proptest! {
    #![proptest_config(config(500, 0xC0111))]
    /// The bounding-volume prefilter never changes the answer of the exact tests.
    #[test]
    fn checker_agrees_with_brute_force(q in q_strategy()) {
        // `both_answers_occur_on_random_configurations` keeps this from being vacuous.
        let panda = astra_robots::panda();
        let scene = Scene::from_file(scenes_dir().join("tabletop.toml")).unwrap();
        let checker = CollisionChecker::new(&panda, &scene);
        let mut data = checker.data();
        let fast = checker
            .first_collision(&mut data, &q)
            .unwrap()
            .map(|(a, b)| ordered(checker.body_name(a), checker.body_name(b)));
        let brute = brute_force(&panda, &scene, &q);
        prop_assert_eq!(fast.is_some(), checker.in_collision(&mut data, &q).unwrap());
        // parry's f32 GJK misjudges pairs within millimetres of touching: link5/link7 at one
        // configuration here are 2.5 mm apart (exact), where parry's intersection test says
        // "intersecting" and its contact query says 1.5 mm (`parry_gjk_report` below). So a
        // disagreement is excused only for the pairs that disagreed, and only when each of
        // them is such a near pair: every pair brute force finds when the checker finds none,
        // or the pair the checker reports when brute force does not find it.
        let disagreeing: Vec<(String, String)> = match &fast {
            None => brute.clone(),
            Some(pair) if brute.contains(pair) => Vec::new(),
            Some(pair) => vec![pair.clone()],
        };
        if !disagreeing.is_empty() {
            let mut near = Vec::new();
            checker.proximities(&mut data, &q, 0.005, &mut near).unwrap();
            let near: Vec<(String, String)> = near
                .iter()
                .filter(|p| p.distance.abs() < 0.005)
                .map(|p| ordered(checker.body_name(p.a), checker.body_name(p.b)))
                .collect();
            for pair in &disagreeing {
                prop_assert!(near.contains(pair), "checker {:?}, brute force {:?}: {:?} is not within 5 mm", fast, brute, pair);
            }
        }
    }

    /// The displacement bound bounds the real motion of every point of every shape (checked
    /// on the shapes' frame origins and bounding-sphere extremes along the segment).
    #[test]
    fn displacement_bound_bounds_every_shape_motion(q0 in q_strategy(), q1 in q_strategy(), t in 0.0f64..1.0) {
        let panda = astra_robots::panda();
        let checker = CollisionChecker::new(&panda, &Scene::default());
        let qt: Vec<f64> = q0.iter().zip(&q1).map(|(a, b)| a + t * (b - a)).collect();
        let bound = checker.displacement_bound(&q0, &qt);
        let mut k0 = KinematicsData::new(&panda);
        let mut kt = KinematicsData::new(&panda);
        forward_kinematics(&panda, &mut k0, &q0).unwrap();
        forward_kinematics(&panda, &mut kt, &qt).unwrap();
        for s in panda.collision_shapes() {
            let r = s.geometry.bounding_radius();
            for offset in [Vector3::zeros(), Vector3::x() * r, Vector3::y() * r, Vector3::z() * r] {
                let p0 = k0.pose(s.link) * s.origin * nalgebra::Point3::from(offset);
                let pt = kt.pose(s.link) * s.origin * nalgebra::Point3::from(offset);
                prop_assert!((pt - p0).norm() <= bound + 1e-12, "moved {} > bound {}", (pt - p0).norm(), bound);
            }
        }
    }
}

proptest! {
    #![proptest_config(config(64, 0xADA7))]
    /// Between two consecutive configurations the adaptive motion check visits, no point of
    /// any shape moves more than the resolution (probed at the shapes' origins and
    /// bounding-sphere extremes, at 8 intermediate configurations per step).
    #[test]
    fn adaptive_motion_steps_stay_within_the_resolution(q0 in q_strategy(), q1 in q_strategy(), res in 0.005..0.02f64) {
        let panda = astra_robots::panda();
        let checker = CollisionChecker::new(&panda, &Scene::default());
        let mut data = checker.data();
        let ts = checker.motion_check_points(&mut data, &q0, &q1, res).unwrap();
        prop_assert_eq!(ts[0], 0.0);
        prop_assert_eq!(*ts.last().unwrap(), 1.0);
        // About half the static bound's number of checks, never more.
        let uniform = (checker.displacement_bound(&q0, &q1) / res).ceil() as usize + 1;
        prop_assert!(ts.len() <= uniform + 1, "{} adaptive vs {} uniform", ts.len(), uniform);
        let at = |t: f64| -> Vec<f64> { q0.iter().zip(&q1).map(|(a, b)| a + t * (b - a)).collect() };
        let mut ka = KinematicsData::new(&panda);
        let mut kb = KinematicsData::new(&panda);
        for w in ts.windows(2) {
            forward_kinematics(&panda, &mut ka, &at(w[0])).unwrap();
            for k in 1..=8 {
                let tb = w[0] + (w[1] - w[0]) * k as f64 / 8.0;
                forward_kinematics(&panda, &mut kb, &at(tb)).unwrap();
                for s in panda.collision_shapes() {
                    let r = s.geometry.bounding_radius();
                    for offset in [Vector3::zeros(), Vector3::x() * r, Vector3::y() * r, Vector3::z() * r, -Vector3::x() * r, -Vector3::y() * r, -Vector3::z() * r] {
                        let pa = ka.pose(s.link) * s.origin * nalgebra::Point3::from(offset);
                        let pb = kb.pose(s.link) * s.origin * nalgebra::Point3::from(offset);
                        prop_assert!((pb - pa).norm() <= res * (1.0 + 1e-9), "moved {} > {}", (pb - pa).norm(), res);
                    }
                }
            }
        }
    }
}

#[test]
fn proximity_matches_the_analytic_distance() {
    // link1's capsule: vertical segment from z = 0.05 to z = 0.333 - 0.05 ... in world
    // z ∈ [0, 0.283] on the base axis, radius 0.07. A sphere of radius 0.05 at x = 0.3:
    // distance 0.3 - 0.07 - 0.05 = 0.18.
    let panda = astra_robots::panda();
    let scene = Scene::from_toml_str(
        "[[obstacle]]\nname = \"ball\"\nshape = \"sphere\"\nsize = [0.05]\nposition = [-0.3, 0.0, 0.15]\n",
        "<test>",
        None,
    )
    .unwrap();
    let checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    let mut out = Vec::new();
    let ready = panda.configuration("ready").unwrap();
    checker
        .proximities(&mut data, ready, 0.5, &mut out)
        .unwrap();
    let link1 = panda.link_id("panda_link1").unwrap();
    let p = out
        .iter()
        .find(|p| p.a == Body::Link(link1) && p.b == Body::Scene(0))
        .expect("link1 within the cutoff");
    assert!((p.distance - 0.18).abs() < 1e-5, "{}", p.distance);
    assert!((p.normal - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-5);
    assert!((p.point_a.x + 0.07).abs() < 1e-5 && (p.point_b.x + 0.25).abs() < 1e-5);
    // Nothing beyond the cutoff is reported.
    checker
        .proximities(&mut data, ready, 0.1, &mut out)
        .unwrap();
    assert!(out.iter().all(|p| p.distance <= 0.1));
    assert!(!out.iter().any(|p| p.a == Body::Link(link1)));
}

#[test]
fn allowed_pairs_are_not_reported_and_others_are() {
    // Fold the hand back onto the arm: joint 4 at its lower limit and joint 6 at 0 bring the
    // hand against link5/link3 for some joint-2 values; search deterministically for a
    // self-collision and check that its pair is not an allowed one.
    let panda = astra_robots::panda();
    let checker = CollisionChecker::new(&panda, &Scene::default());
    let mut data = checker.data();
    let mut found = 0;
    for k in 0..200 {
        let a = -2.8 + 5.6 * (k as f64) / 200.0;
        let q = [0.0, 0.0, a, -3.0, 0.0, 0.0, 0.0, 0.02];
        if let Some((x, y)) = checker.first_collision(&mut data, &q).unwrap() {
            let (Body::Link(la), Body::Link(lb)) = (x, y) else {
                panic!("only robot bodies here")
            };
            assert!(!panda.is_collision_allowed(la, lb));
            found += 1;
        }
    }
    assert!(found > 0, "the folded arm collides with itself somewhere");
    // ready: adjacent capsules overlap, but they are allowed.
    let ready = panda.configuration("ready").unwrap();
    assert!(!checker.in_collision(&mut data, ready).unwrap());
}

#[test]
fn attached_objects_move_with_the_hand() {
    let panda = astra_robots::panda();
    let mut kin = KinematicsData::new(&panda);
    let open = panda.configuration("ready_open").unwrap().to_vec();
    let tcp = panda.tcp().unwrap();
    let grasp = frame_pose(&panda, &mut kin, &open, tcp)
        .unwrap()
        .translation
        .vector;
    let mut turned = open.clone();
    turned[0] = 0.8;
    let probe = frame_pose(&panda, &mut kin, &turned, tcp)
        .unwrap()
        .translation
        .vector;
    let text = format!(
        "[[object]]\nname = \"cube\"\nshape = \"box\"\nsize = [0.05, 0.05, 0.05]\nposition = [{}, {}, {}]\nmass = 0.1\n\
         [[obstacle]]\nname = \"probe\"\nshape = \"sphere\"\nsize = [0.01]\nposition = [{}, {}, {}]\n",
        grasp.x, grasp.y, grasp.z, probe.x, probe.y, probe.z
    );
    let scene = Scene::from_toml_str(&text, "<test>", None).unwrap();
    let mut checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    // Between the open fingers the cube touches nothing; at `turned` the probe sits between
    // the fingers and touches nothing either.
    assert_eq!(checker.first_collision(&mut data, &open).unwrap(), None);
    assert_eq!(checker.first_collision(&mut data, &turned).unwrap(), None);
    checker.attach("cube", "panda_hand", &open).unwrap();
    assert_eq!(checker.attached_names(), ["cube"]);
    assert_eq!(checker.first_collision(&mut data, &open).unwrap(), None);
    let hit = checker
        .first_collision(&mut data, &turned)
        .unwrap()
        .expect("the carried cube hits the probe");
    assert_eq!(checker.body_name(hit.0), "cube");
    assert_eq!(checker.body_name(hit.1), "probe");
    assert!(checker.attach("nothing", "panda_hand", &open).is_err());
}

#[test]
fn motion_checks_find_obstacles_between_free_ends() {
    let panda = astra_robots::panda();
    // A thin wall the TCP must sweep through when joint 1 turns from -0.6 to 0.6.
    let scene = Scene::from_toml_str(
        "[[obstacle]]\nname = \"wall\"\nshape = \"box\"\nsize = [0.3, 0.004, 0.3]\nposition = [0.45, 0.0, 0.45]\n",
        "<test>",
        None,
    )
    .unwrap();
    let checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    let mut a = panda.configuration("ready").unwrap().to_vec();
    let mut b = a.clone();
    a[0] = -0.6;
    b[0] = 0.6;
    assert!(!checker.in_collision(&mut data, &a).unwrap());
    assert!(!checker.in_collision(&mut data, &b).unwrap());
    let t = checker
        .first_collision_on_motion(&mut data, &a, &b, 0.005)
        .unwrap()
        .expect("the wall is hit");
    assert!(t > 0.0 && t < 1.0);
    // The same motion on the far side of the base (joint 1 from 2.0 to 2.8) is free.
    let (mut c, mut d) = (a.clone(), b.clone());
    c[0] = 2.0;
    d[0] = 2.8;
    assert!(checker.motion_is_valid(&mut data, &c, &d, 0.005).unwrap());
    assert!(checker.motion_is_valid(&mut data, &c, &d, 0.0).is_err());
}

/// Random configurations in the tabletop scene give both answers, so the brute-force
/// agreement above exercises collisions and free configurations alike.
#[test]
fn both_answers_occur_on_random_configurations() {
    use rand::{Rng, SeedableRng};
    let panda = astra_robots::panda();
    let scene = Scene::from_file(scenes_dir().join("tabletop.toml")).unwrap();
    let checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let n = 400;
    let colliding = (0..n)
        .filter(|_| {
            let q: Vec<f64> = (0..panda.nq())
                .map(|i| rng.random_range(lo[i]..=hi[i]))
                .collect();
            checker.in_collision(&mut data, &q).unwrap()
        })
        .count();
    assert!(
        colliding > n / 10 && colliding < n * 9 / 10,
        "{colliding} of {n} collide"
    );
}

/// The measurements behind the comments on parry's GJK in this file and in `narrow.rs`:
/// `cargo test --release -p astra-control --test collision parry_gjk_report -- --ignored --nocapture`
#[test]
#[ignore = "a report on a dependency, not a check: run with --ignored --nocapture"]
fn parry_gjk_report() {
    use astra_robots::Geometry;
    use nalgebra::{IsometryMatrix3, Matrix3, Point3, Rotation3, Translation3};
    use parry3d::shape::{Ball, Segment, SharedShape};
    // A finger-sized box and a segment (a capsule's core) from the narrow-phase property test.
    let rot =
        |m: [f64; 9]| Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&m).transpose());
    let xa = IsometryMatrix3::from_parts(
        Translation3::new(0.18558677862033204, 0.0, 0.2544766733083885),
        rot([
            0.20594026665193604,
            -0.588044499198858,
            0.7821715115838044,
            0.0296230221054542,
            0.802684934666468,
            0.595667165639359,
            -0.9781160887812188,
            -0.09950157094966902,
            0.1827248046814628,
        ]),
    );
    let xb = IsometryMatrix3::from_parts(
        Translation3::new(0.12118737809042374, 0.0, 0.0),
        rot([
            0.03697363202232501,
            -0.33283433141248936,
            -0.9422601861313459,
            0.33283433141248936,
            -0.8849681630219215,
            0.3256572711775475,
            -0.9422601861313459,
            -0.3256572711775475,
            0.07805820495575333,
        ]),
    );
    let half = Vector3::new(0.005, 0.005, 0.01853784743064125 / 2.0);
    let cuboid = Geometry::Box { size: half * 2.0 }.to_parry().unwrap();
    let h = 0.23010928984234352f64 / 2.0;
    let seg = SharedShape::new(Segment::new(
        parry3d::math::Vector::new(0.0, 0.0, -h as f32),
        parry3d::math::Vector::new(0.0, 0.0, h as f32),
    ));
    let gjk = parry3d::query::distance(
        &to_parry_pose(&xa),
        cuboid.as_ref(),
        &to_parry_pose(&xb),
        seg.as_ref(),
    )
    .unwrap()
    .distance;
    let ball = SharedShape::new(Ball::new(0.0));
    let (mut exact, mut points): (f64, f64) = (f64::MAX, f64::MAX);
    for i in 0..=2000 {
        let w = xb * Point3::new(0.0, 0.0, -h + 2.0 * h * i as f64 / 2000.0);
        let l = xa.inverse() * w;
        exact = exact.min((l.coords - l.coords.inf(&half).sup(&-half)).norm());
        let p = parry3d::query::distance(
            &to_parry_pose(&xa),
            cuboid.as_ref(),
            &to_parry_pose(&IsometryMatrix3::translation(w.x, w.y, w.z)),
            ball.as_ref(),
        )
        .unwrap()
        .distance as f64;
        points = points.min(p);
    }
    println!(
        "segment vs box: parry GJK {gjk:.5} m, 2001 exact point distances {exact:.5} m, 2001 parry point queries {points:.5} m"
    );
    // link5 / link7 of the Panda near contact.
    let panda = astra_robots::panda();
    let checker = CollisionChecker::new(&panda, &Scene::default());
    let mut data = checker.data();
    let q = [0.0, 0.0, 0.0, -0.0698, 0.0, 3.672060642161309, 0.0, 0.0];
    let mut prox = Vec::new();
    checker.proximities(&mut data, &q, 0.01, &mut prox).unwrap();
    let mut kin = KinematicsData::new(&panda);
    forward_kinematics(&panda, &mut kin, &q).unwrap();
    let shapes = panda.collision_shapes();
    let l5 = panda.link_id("panda_link5").unwrap();
    let l7 = panda.link_id("panda_link7").unwrap();
    let exact = prox
        .iter()
        .filter(|p| {
            p.a == Body::Link(l5) && p.b == Body::Link(l7)
                || p.a == Body::Link(l7) && p.b == Body::Link(l5)
        })
        .map(|p| p.distance)
        .fold(f64::INFINITY, f64::min);
    for a in shapes.iter().filter(|s| s.link == l5) {
        for b in shapes.iter().filter(|s| s.link == l7) {
            let (pa, pb) = (
                to_parry_pose(&(kin.pose(a.link) * a.origin)),
                to_parry_pose(&(kin.pose(b.link) * b.origin)),
            );
            let hit =
                parry3d::query::intersection_test(&pa, a.shape.as_ref(), &pb, b.shape.as_ref())
                    .unwrap()
                    .intersecting;
            let contact =
                parry3d::query::contact(&pa, a.shape.as_ref(), &pb, b.shape.as_ref(), 0.01)
                    .unwrap()
                    .map(|c| c.dist);
            println!(
                "link5/link7 shapes: parry intersecting {hit}, parry contact distance {contact:?}; the checker's exact distance {exact:.5} m"
            );
        }
    }
}

/// Whether two links' shapes not allowed to touch intersect: the rounded meshes as `thin`
/// has them, the other shapes as `model` has them (`thin` is `model` grown).
/// The shapes the arm meets itself with: `thin`'s (`model` grown) for the rounded meshes,
/// `model`'s for the rest.
fn own_shapes<'a>(
    model: &'a RobotModel,
    thin: &'a RobotModel,
) -> Vec<&'a astra_robots::CollisionShape> {
    model
        .collision_shapes()
        .iter()
        .zip(thin.collision_shapes())
        .map(|(m, t)| match m.geometry {
            astra_robots::Geometry::RoundedMesh { .. } => t,
            _ => m,
        })
        .collect()
}

fn self_contact(model: &RobotModel, thin: &RobotModel, q: &[f64]) -> bool {
    let mut kin = KinematicsData::new(model);
    forward_kinematics(model, &mut kin, q).unwrap();
    let shapes = own_shapes(model, thin);
    let pose = |s: &astra_robots::CollisionShape| to_parry_pose(&(kin.pose(s.link) * s.origin));
    shapes.iter().enumerate().any(|(i, a)| {
        shapes[i + 1..].iter().any(|b| {
            !model.is_collision_allowed(a.link, b.link)
                && touch(&pose(a), a.shape.as_ref(), &pose(b), b.shape.as_ref())
        })
    })
}

/// The mesh model (`astra_robots::panda_meshes`) is checked against the scene with its hulls
/// grown by the full margin and against itself with them grown by
/// [`astra_control::collision::SELF_BORDER_M`]: over random configurations the checker's
/// verdict is brute force's with those shapes, both kinds of contact occur, and some
/// configurations are free only because of the smaller border.
#[test]
fn the_mesh_model_checks_itself_with_the_self_border() {
    use rand::{Rng, SeedableRng};
    let meshes = astra_robots::panda_meshes();
    let thin = meshes.grown(astra_control::collision::SELF_BORDER_M - meshes.safety_margin());
    let scene = Scene::from_file(scenes_dir().join("tabletop.toml")).unwrap();
    let empty = Scene::from_toml_str("", "<empty>", None).unwrap();
    let checker = CollisionChecker::new(&meshes, &scene);
    let mut data = checker.data();
    let names: Vec<String> = scene.bodies().map(|b| b.name.clone()).collect();
    let (lo, hi) = meshes.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5E1F);
    let (mut env_hits, mut self_hits, mut spared) = (0, 0, 0);
    for _ in 0..300 {
        let q: Vec<f64> = (0..meshes.nq())
            .map(|d| rng.random_range(lo[d]..=hi[d]))
            .collect();
        let env = brute_force(&meshes, &scene, &q)
            .into_iter()
            .any(|(a, b)| names.contains(&a) || names.contains(&b));
        let own = self_contact(&meshes, &thin, &q);
        let grown_own = !brute_force(&meshes, &empty, &q).is_empty();
        env_hits += usize::from(env);
        self_hits += usize::from(own && !env);
        spared += usize::from(grown_own && !own && !env);
        assert_eq!(
            checker.in_collision(&mut data, &q).unwrap(),
            env || own,
            "q = {q:?}: scene {env}, itself {own}; checker {:?}",
            checker
                .first_collision(&mut data, &q)
                .unwrap()
                .map(|(a, b)| ordered(checker.body_name(a), checker.body_name(b)))
        );
    }
    println!("of 300: against the scene {env_hits}, only itself {self_hits}, spared {spared}");
    assert!(env_hits > 0 && self_hits > 0 && spared > 0);
}

/// The mesh model's proximities (the hulls' enclosing capsules spare parry only where they
/// miss): over random configurations, every pair within the cutoff by brute force (parry's
/// contact on the hulls, grown by the full margin against the scene and by
/// [`astra_control::collision::SELF_BORDER_M`] against the arm) is reported at the same
/// distance, and nothing else.
#[test]
fn the_mesh_models_proximities_are_brute_forces() {
    use rand::{Rng, SeedableRng};
    use std::collections::BTreeMap;
    const CUTOFF: f64 = 0.05;
    let meshes = astra_robots::panda_meshes();
    let thin = meshes.grown(astra_control::collision::SELF_BORDER_M - meshes.safety_margin());
    let scene = Scene::from_file(scenes_dir().join("tabletop.toml")).unwrap();
    let checker = CollisionChecker::new(&meshes, &scene);
    let mut data = checker.data();
    let (lo, hi) = meshes.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0xB0_0D);
    let mut out = Vec::new();
    let (mut pairs, mut near_self) = (0, 0);
    for _ in 0..150 {
        let q: Vec<f64> = (0..meshes.nq())
            .map(|d| rng.random_range(lo[d]..=hi[d]))
            .collect();
        let mut kin = KinematicsData::new(&meshes);
        forward_kinematics(&meshes, &mut kin, &q).unwrap();
        let pose = |s: &astra_robots::CollisionShape| to_parry_pose(&(kin.pose(s.link) * s.origin));
        // The nearest distance of each pair of names within the cutoff.
        let mut expected: BTreeMap<(String, String), f64> = BTreeMap::new();
        let mut note = |a: &str, b: &str, d: f64| {
            let e = expected.entry(ordered(a, b)).or_insert(d);
            *e = e.min(d);
        };
        let shapes = meshes.collision_shapes();
        for s in shapes {
            if !moves(&meshes, s) {
                continue;
            }
            for b in scene.bodies() {
                let c = parry3d::query::contact(
                    &pose(s),
                    s.shape.as_ref(),
                    &to_parry_pose(&b.pose),
                    b.shape.as_ref(),
                    CUTOFF as f32,
                )
                .unwrap();
                if let Some(c) = c {
                    note(&meshes.link(s.link).name, &b.name, c.dist as f64);
                }
            }
        }
        let own = own_shapes(&meshes, &thin);
        for (i, a) in own.iter().enumerate() {
            for b in &own[i + 1..] {
                if meshes.is_collision_allowed(a.link, b.link) {
                    continue;
                }
                let c = parry3d::query::contact(
                    &pose(a),
                    a.shape.as_ref(),
                    &pose(b),
                    b.shape.as_ref(),
                    CUTOFF as f32,
                )
                .unwrap();
                if let Some(c) = c {
                    note(
                        &meshes.link(a.link).name,
                        &meshes.link(b.link).name,
                        c.dist as f64,
                    );
                    near_self += 1;
                }
            }
        }
        checker
            .proximities(&mut data, &q, CUTOFF, &mut out)
            .unwrap();
        let mut got: BTreeMap<(String, String), f64> = BTreeMap::new();
        for p in &out {
            let e = got
                .entry(ordered(checker.body_name(p.a), checker.body_name(p.b)))
                .or_insert(p.distance);
            *e = e.min(p.distance);
        }
        // The same pairs at the same distances; a pair within 0.1 mm of the cutoff may fall on
        // either side of it (f32 hulls built twice).
        let inside = |d: &f64| *d < CUTOFF - 1e-4;
        for (k, d) in expected.iter().filter(|(_, d)| inside(d)) {
            let g = got
                .get(k)
                .unwrap_or_else(|| panic!("q = {q:?}: {k:?} at {d} missing"));
            assert!((g - d).abs() < 1e-4, "q = {q:?}, {k:?}: {g} vs {d}");
        }
        for (k, g) in got.iter().filter(|(_, d)| inside(d)) {
            assert!(
                expected.contains_key(k),
                "q = {q:?}: {k:?} at {g} not by brute force"
            );
        }
        pairs += expected.len();
    }
    println!("pairs within {CUTOFF} m: {pairs}, of them arm against itself {near_self}");
    assert!(pairs > 100 && near_self > 10);
}
