//! Pose IK: random reachable targets converge within tolerance and limits, free axes stay free,
//! typed failures.

mod common;
use common::*;

use std::path::Path;

use astra_control::{CollisionChecker, IkError, IkOptions, PoseIk, Scene, pose_error};
use nalgebra::{IsometryMatrix3, Rotation3, Translation3, Vector3};
use proptest::prelude::*;

proptest! {
    #![proptest_config(config(300, 0x1c))]

    /// FK of the returned configuration is the target within tolerance, and the configuration
    /// is within the joint limits.
    #[test]
    fn random_reachable_targets_converge(q_goal in q_strategy()) {
        let panda = astra_robots::panda();
        let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
        let target = tcp_pose(&q_goal);
        let options = IkOptions::default();
        let sol = ik.solve(&target, &ready(), &options, None).unwrap();
        let e = pose_error(&tcp_pose(&sol.q), &target);
        prop_assert!(e.fixed_rows::<3>(0).norm() <= 1e-5);
        prop_assert!(e.fixed_rows::<3>(3).norm() <= 1e-4);
        prop_assert!(panda.limit_violations(&sol.q).is_empty());
        prop_assert!((sol.position_error - e.fixed_rows::<3>(0).norm()).abs() < 1e-12);
        // Joints outside the chain (the fingers) keep the seed's values.
        prop_assert_eq!(sol.q[7], ready()[7]);
    }

    /// With the weight of rotation about the target's z axis at zero, a target spun about its
    /// own z by any angle is reached in position and in the tool axis' direction.
    #[test]
    fn zero_weight_frees_rotation_about_the_tool_axis(q_goal in q_strategy(), spin in -3.0..3.0f64) {
        let panda = astra_robots::panda();
        let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
        let reachable = tcp_pose(&q_goal);
        let spun = reachable * IsometryMatrix3::from_parts(
            Translation3::identity(),
            Rotation3::from_axis_angle(&Vector3::z_axis(), spin),
        );
        let options = IkOptions { weights: [1.0, 1.0, 1.0, 1.0, 1.0, 0.0], ..IkOptions::default() };
        let sol = ik.solve(&spun, &ready(), &options, None).unwrap();
        let x = tcp_pose(&sol.q);
        prop_assert!((x.translation.vector - spun.translation.vector).norm() <= 1e-5);
        let z_reached = x.rotation.matrix().column(2).into_owned();
        let z_target = spun.rotation.matrix().column(2).into_owned();
        prop_assert!(z_reached.angle(&z_target) <= 1e-4);
    }
}

#[test]
fn same_options_give_the_same_answer() {
    let panda = astra_robots::panda();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let mut q_goal = ready();
    q_goal[0] = -2.5;
    q_goal[1] = 1.2;
    q_goal[5] = 0.3;
    let target = tcp_pose(&q_goal);
    let options = IkOptions::default();
    let a = ik.solve(&target, &ready(), &options, None).unwrap();
    let b = ik.solve(&target, &ready(), &options, None).unwrap();
    assert_eq!(a, b);
}

#[test]
fn failures_are_typed() {
    let panda = astra_robots::panda();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let options = IkOptions::default();
    // Beyond the arm's reach.
    let far = IsometryMatrix3::translation(2.0, 0.0, 0.5);
    assert!(matches!(
        ik.solve(&far, &ready(), &options, None),
        Err(IkError::OutOfReach { .. })
    ));
    // NaN in the target.
    let nan = IsometryMatrix3::translation(f64::NAN, 0.0, 0.5);
    assert_eq!(
        ik.solve(&nan, &ready(), &options, None),
        Err(IkError::NonFiniteTarget)
    );
    // A seed of the wrong length or with NaN.
    let ok_target = tcp_pose(&ready());
    assert!(matches!(
        ik.solve(&ok_target, &[0.0; 3], &options, None),
        Err(IkError::Seed(_))
    ));
    let mut bad = ready();
    bad[2] = f64::NAN;
    assert!(matches!(
        ik.solve(&ok_target, &bad, &options, None),
        Err(IkError::Seed(_))
    ));
    // An unknown frame.
    assert!(matches!(
        PoseIk::new(&panda, "no_such_link"),
        Err(IkError::UnknownFrame(_))
    ));
    // Inside the reach sphere but not reachable with the joint limits: right below the base.
    let below = IsometryMatrix3::translation(0.0, 0.0, -0.3);
    let quick = IkOptions {
        max_attempts: 10,
        ..IkOptions::default()
    };
    assert!(matches!(
        ik.solve(&below, &ready(), &quick, None),
        Err(IkError::Unreachable { .. } | IkError::DidNotConverge { .. })
    ));
    // The opt-in wall-clock budget: spent after the first attempt, its own error.
    let hurried = IkOptions {
        time_limit: Some(std::time::Duration::ZERO),
        ..IkOptions::default()
    };
    assert!(matches!(
        ik.solve(&below, &ready(), &hurried, None),
        Err(IkError::Deadline { attempts: 1, .. })
    ));
}

#[test]
fn collision_free_option_rejects_colliding_solutions() {
    let panda = astra_robots::panda();
    let scene = Scene::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml"),
    )
    .unwrap();
    let checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let options = IkOptions {
        max_attempts: 10,
        ..IkOptions::default()
    };
    // The TCP pointing down 1 cm inside the table top: reachable, but the fingers are in the
    // table in every solution.
    let mut inside = tcp_pose(&ready());
    inside.translation.vector = Vector3::new(0.3, -0.1, -0.01);
    match ik.solve(&inside, &ready(), &options, Some((&checker, &mut data))) {
        Err(IkError::OnlyColliding { count, a, b, q }) => {
            assert!(count >= 1);
            assert!(b == "table" || a == "table", "{a} / {b}");
            assert!(checker.in_collision(&mut data, &q).unwrap());
        }
        other => panic!("expected OnlyColliding, got {other:?}"),
    }
    // Without the checker the same target is solved.
    assert!(ik.solve(&inside, &ready(), &options, None).is_ok());
    // A pose 20 cm above the table is solved collision-free.
    let mut above = inside;
    above.translation.vector.z = 0.2;
    let sol = ik
        .solve(&above, &ready(), &options, Some((&checker, &mut data)))
        .unwrap();
    assert!(!checker.in_collision(&mut data, &sol.q).unwrap());
}
