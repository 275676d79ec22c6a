//! Feasibility of produced motions, on random problems: random tabletop scenes of boxes,
//! random collision-free start states (at rest or moving), random reachable goals (poses or
//! configurations). Every plan starts exactly at the start, ends at rest at the goal, holds
//! every limit (analytically per piece) and is collision-free at the checker's resolution;
//! when no plan is returned, the error is typed and not an internal-check failure.
//!
//! Default run: 500 cases. The long run (100,000 cases, about an hour on two cores):
//! `cargo test --release -p astra-control --test feasibility -- --ignored`.

mod common;
use common::*;

use astra_control::planner::{PlanError, PlanOptions, Planner};
use astra_control::trajectory::JointState;
use astra_control::{CollisionChecker, Scene};
use astra_robots::{KinematicsData, RobotModel, frame_pose};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

/// A table plus `boxes` random boxes standing on it in front of the robot.
fn random_scene(rng: &mut rand_chacha::ChaCha8Rng, boxes: usize) -> Scene {
    let mut text = String::from(
        "[[obstacle]]\nname = \"table\"\nshape = \"box\"\nsize = [1.4, 1.8, 0.04]\nposition = [0.35, 0.0, -0.02]\n",
    );
    for k in 0..boxes {
        let (sx, sy, sz) = (
            rng.random_range(0.03..0.2),
            rng.random_range(0.03..0.2),
            rng.random_range(0.03..0.3),
        );
        let (x, y) = (rng.random_range(0.3..0.8), rng.random_range(-0.5..0.5));
        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        text.push_str(&format!(
            "[[obstacle]]\nname = \"box{k}\"\nshape = \"box\"\nsize = [{sx}, {sy}, {sz}]\nposition = [{x}, {y}, {}]\nrpy = [0.0, 0.0, {yaw}]\n",
            sz / 2.0
        ));
    }
    Scene::from_toml_str(&text, "<random>", None).expect("generated scenes are valid")
}

fn random_free_q(
    rng: &mut rand_chacha::ChaCha8Rng,
    checker: &CollisionChecker,
) -> Option<Vec<f64>> {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    let mut data = checker.data();
    for _ in 0..200 {
        let mut q: Vec<f64> = (0..panda.nq())
            .map(|i| rng.random_range(lo[i]..=hi[i]))
            .collect();
        q[7] = 0.0;
        if !checker.in_collision(&mut data, &q).unwrap() {
            return Some(q);
        }
    }
    None
}

fn check_case(seed: u64) -> Result<(), TestCaseError> {
    check_case_outcome(seed, &astra_robots::panda()).map(|_| ())
}

/// `Ok(true)` when a plan for `panda` (the built-in Panda, with its capsules or its meshes)
/// was returned and passed every check, `Ok(false)` for a typed failure.
fn check_case_outcome(seed: u64, panda: &RobotModel) -> Result<bool, TestCaseError> {
    let panda = panda.clone();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let boxes = rng.random_range(0..6);
    let scene = random_scene(&mut rng, boxes);
    let checker = CollisionChecker::new(&panda, &scene);
    let Some(q0) = random_free_q(&mut rng, &checker) else {
        return Ok(false);
    };
    let Some(q1) = random_free_q(&mut rng, &checker) else {
        return Ok(false);
    };
    let mut start = JointState::at_rest(&q0);
    if rng.random_bool(0.3) {
        for d in 0..7 {
            start.qd[d] = rng.random_range(-0.3..0.3) * panda.dof_limits(d).velocity;
        }
    }
    let options = PlanOptions {
        max_nodes: 3_000,
        random_seed: seed,
        ..PlanOptions::default()
    };
    let mut planner = Planner::new(&panda, &scene, options).unwrap();
    let to_pose = rng.random_bool(0.5);
    let result = if to_pose {
        let mut kin = KinematicsData::new(&panda);
        let target = frame_pose(&panda, &mut kin, &q1, panda.tcp().unwrap()).unwrap();
        planner
            .plan_to_pose(&start, &target)
            .map(|p| (p, Some(target)))
    } else {
        planner.plan_to_config(&start, &q1).map(|p| (p, None))
    };
    let (plan, target) = match result {
        Ok(x) => x,
        Err(PlanError::Invalid(why)) => {
            return Err(TestCaseError::fail(format!("internal check failed: {why}")));
        }
        // Typed failures: no path in the budget, a moving start whose stop cannot keep the
        // limits or collides, an IK failure.
        Err(
            PlanError::NoPath { .. }
            | PlanError::StopCollides { .. }
            | PlanError::Trajectory(_)
            | PlanError::Ik(_),
        ) => return Ok(false),
        Err(e) => return Err(TestCaseError::fail(format!("unexpected failure: {e}"))),
    };
    let traj = &plan.trajectory;
    // Limits, analytically.
    let v = traj.limit_violations(planner.limits(), 1e-9);
    prop_assert!(v.is_empty(), "{:?}", v);
    // Start and end.
    let s = traj.at(0.0);
    let e = traj.at(traj.duration());
    prop_assert_eq!(s.q.len(), panda.nq());
    for d in 0..panda.nq() {
        prop_assert!(
            (s.q[d] - start.q[d]).abs() < 1e-12 && (s.qd[d] - start.qd[d]).abs() < 1e-12,
            "joint {} does not start at the start",
            d
        );
        prop_assert!(
            e.qd[d].abs() < 1e-8 && e.qdd[d].abs() < 1e-8,
            "joint {} does not end at rest",
            d
        );
    }
    match target {
        Some(x) => {
            let mut kin = KinematicsData::new(&panda);
            let reached = frame_pose(&panda, &mut kin, &e.q, panda.tcp().unwrap()).unwrap();
            // The IK's default tolerances: 10 µm and 0.1 mrad (the angle of the residual).
            let ik = astra_control::IkOptions::default();
            let err = astra_control::pose_error(&reached, &x);
            let (dp, angle) = (err.fixed_rows::<3>(0).norm(), err.fixed_rows::<3>(3).norm());
            prop_assert!(
                dp < ik.position_tolerance + 1e-8,
                "position off by {} m",
                dp
            );
            prop_assert!(
                angle < ik.rotation_tolerance + 1e-8,
                "orientation off by {} rad",
                angle
            );
        }
        None => {
            prop_assert_eq!(e.q.len(), q1.len());
            for (d, (reached, goal)) in e.q.iter().zip(&q1).enumerate() {
                prop_assert!(
                    (reached - goal).abs() < 1e-8,
                    "joint {} ends at {} for {}",
                    d,
                    reached,
                    goal
                );
            }
        }
    }
    // Collision-free at the documented resolution. Plans are checked at configurations
    // where no point moves more than 5 mm between two checks, so a point anywhere in between
    // is within 2.5 mm of where the same material point was at a checked, collision-free
    // configuration: every shape shrunk by 2.5 mm (capsule radii, box half extents) never
    // touches anything. Checked here with such a shrunk Panda, at 1 ms samples joined by
    // 1 mm-resolution segment checks. (With the 1 cm inflation of the Panda's capsules this
    // keeps the uninflated capsules 7.5 mm clear; with the mesh model, Franka's own collision
    // meshes, which the capsules do not cover.)
    let shrunk = panda.grown(-0.0025);
    let strict = CollisionChecker::new(&shrunk, &scene);
    let mut sdata = strict.data();
    let samples = traj.samples(0.001);
    for w in samples.windows(2) {
        let hit = strict
            .first_collision_on_motion(&mut sdata, &w[0].q, &w[1].q, 0.001)
            .unwrap();
        prop_assert!(
            hit.is_none(),
            "shrunk robot collides between t = {} and {}",
            w[0].t,
            w[1].t
        );
    }
    Ok(true)
}

proptest! {
    #![proptest_config(config(500, 0xFEA5))]
    #[test]
    fn random_planning_problems(seed in any::<u64>()) {
        check_case(seed)?;
    }
}

proptest! {
    #![proptest_config(config(60, 0xFEA7))]
    /// The same with the mesh model (`astra_robots::panda_meshes`): the plans keep the hulls of
    /// Franka's collision meshes 7.5 mm clear, so the real arm's surface too. Fewer cases: the
    /// hulls go through parry's GJK where their enclosing capsules meet, slower than the
    /// capsules' exact paths.
    #[test]
    fn random_planning_problems_with_the_mesh_model(seed in any::<u64>()) {
        check_case_outcome(seed, &astra_robots::panda_meshes())?;
    }
}

proptest! {
    #![proptest_config(config(100_000, 0xFEA6))]
    #[test]
    #[ignore = "long run: cargo test --release -p astra-control --test feasibility -- --ignored"]
    fn random_planning_problems_long(seed in any::<u64>()) {
        check_case(seed)?;
    }
}

/// The properties above are not vacuous: most random problems are solved, with either model.
#[test]
fn most_random_problems_are_solved() {
    for (panda, n, min) in [
        (astra_robots::panda(), 100usize, 95usize),
        (astra_robots::panda_meshes(), 30, 27),
    ] {
        let solved = (0..n as u64)
            .filter(|s| check_case_outcome(s.wrapping_mul(0x9E37_79B9_7F4A_7C15), &panda).unwrap())
            .count();
        eprintln!("{}: {solved} of {n} random problems solved", panda.source());
        assert!(solved >= min, "{}: {solved} of {n} solved", panda.source());
    }
}
