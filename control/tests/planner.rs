//! Planning: direct motions, RRT-Connect around obstacles, poses, Cartesian lines, moving
//! starts, typed failures; every plan checked independently (limits, dense collision checks).

mod common;
use common::*;

use std::path::Path;
use std::time::Duration;

use astra_control::planner::{PlanError, PlanKind, PlanOptions, Planner};
use astra_control::trajectory::{JointState, JointTrajectory};
use astra_control::{CollisionChecker, Scene};
use astra_robots::{KinematicsData, frame_pose};

fn scene(name: &str) -> Scene {
    Scene::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios/scenes")
            .join(name),
    )
    .unwrap()
}

/// An independent check: every 0.5 ms collision-free (checker on the same scene), limits
/// analytic, starts at `start`, ends at rest at `goal`.
fn assert_valid(
    traj: &JointTrajectory,
    scene: &Scene,
    planner: &Planner,
    start: &JointState,
    goal: &[f64],
) {
    let panda = astra_robots::panda();
    let checker = CollisionChecker::new(&panda, scene);
    let mut data = checker.data();
    for p in traj.samples(0.0005) {
        assert!(
            !checker.in_collision(&mut data, &p.q).unwrap(),
            "collision at t = {}: {:?}",
            p.t,
            checker.first_collision(&mut data, &p.q).unwrap()
        );
    }
    assert!(traj.limit_violations(planner.limits(), 1e-9).is_empty());
    let s = traj.at(0.0);
    let e = traj.at(traj.duration());
    for (d, g) in goal.iter().enumerate().take(7) {
        assert!((s.q[d] - start.q[d]).abs() < 1e-12);
        assert!((s.qd[d] - start.qd[d]).abs() < 1e-12);
        assert!((e.q[d] - g).abs() < 1e-8, "end joint {d}");
        assert!(e.qd[d].abs() < 1e-8 && e.qdd[d].abs() < 1e-8);
    }
}

#[test]
fn direct_motion_over_the_table() {
    let panda = astra_robots::panda();
    let sc = scene("tabletop.toml");
    let mut planner = Planner::new(&panda, &sc, PlanOptions::default()).unwrap();
    let start = JointState::at_rest(&ready());
    let mut goal = ready();
    goal[0] = -0.9;
    goal[3] = -2.0;
    let plan = planner.plan_to_config(&start, &goal).unwrap();
    assert_eq!(plan.kind, PlanKind::Direct);
    assert_valid(&plan.trajectory, &sc, &planner, &start, &goal);
}

#[test]
fn around_a_wall_with_rrt_connect() {
    let panda = astra_robots::panda();
    let (sc, _, _) = wall_scene();
    let mut planner = Planner::new(&panda, &sc, PlanOptions::default()).unwrap();
    let (_, a, b) = wall_scene();
    let checker = CollisionChecker::new(&panda, &sc);
    let mut data = checker.data();
    assert!(!checker.in_collision(&mut data, &a).unwrap());
    assert!(!checker.in_collision(&mut data, &b).unwrap());
    assert!(
        !checker.motion_is_valid(&mut data, &a, &b, 0.005).unwrap(),
        "the wall blocks the direct motion"
    );
    let start = JointState::at_rest(&a);
    let plan = planner.plan_to_config(&start, &b).unwrap();
    assert!(
        matches!(plan.kind, PlanKind::Sampled { .. }),
        "{:?}",
        plan.kind
    );
    assert_valid(&plan.trajectory, &sc, &planner, &start, &b);
    // Same seed, same plan.
    let again = planner.plan_to_config(&start, &b).unwrap();
    assert_eq!(plan.path, again.path);
}

#[test]
fn to_a_pose_and_along_the_tool_axis() {
    let panda = astra_robots::panda();
    let sc = scene("tabletop.toml");
    let mut planner = Planner::new(&panda, &sc, PlanOptions::default()).unwrap();
    let start = JointState::at_rest(&ready());
    let mut kin = KinematicsData::new(&panda);
    let tcp = panda.tcp().unwrap();
    // 15 cm above the table, pointing down.
    let mut above = frame_pose(&panda, &mut kin, &ready(), tcp).unwrap();
    above.translation.vector = nalgebra::Vector3::new(0.35, -0.15, 0.15);
    let plan = planner.plan_to_pose(&start, &above).unwrap();
    let goal = plan.path.last().unwrap().clone();
    assert_valid(&plan.trajectory, &sc, &planner, &start, &goal);
    let x = frame_pose(&panda, &mut kin, &goal, tcp).unwrap();
    assert!((x.translation.vector - above.translation.vector).norm() < 1e-5);
    // Approach 10 cm along the tool axis (down), then retreat.
    let approach = planner.cartesian(&goal, 0.1).unwrap();
    assert_eq!(approach.kind, PlanKind::Cartesian);
    let end = approach.path.last().unwrap().clone();
    assert_valid(
        &approach.trajectory,
        &sc,
        &planner,
        &JointState::at_rest(&goal),
        &end,
    );
    // The line starts at the TCP pose of the IK solution (within 1e-5 m of `above`).
    let x0 = frame_pose(&panda, &mut kin, &goal, tcp).unwrap();
    let z_axis = x0.rotation.matrix().column(2).into_owned();
    for p in approach.trajectory.samples(0.0005) {
        let x = frame_pose(&panda, &mut kin, &p.q, tcp).unwrap();
        let rel = x.translation.vector - x0.translation.vector;
        // Distance from the 10 cm segment.
        let along = rel.dot(&z_axis).clamp(0.0, 0.1);
        let off = (rel - z_axis * along).norm();
        assert!(off <= 1e-3 + 1e-6, "{off} m off the segment at t = {}", p.t);
    }
    let xe = frame_pose(&panda, &mut kin, &end, tcp).unwrap();
    assert!((xe.translation.vector - (x0.translation.vector + z_axis * 0.1)).norm() < 1e-3);
    let retreat = planner.cartesian(&end, -0.1).unwrap();
    let back = frame_pose(&panda, &mut kin, retreat.path.last().unwrap(), tcp).unwrap();
    assert!((back.translation.vector - above.translation.vector).norm() < 1e-3);
}

#[test]
fn from_a_moving_start() {
    let panda = astra_robots::panda();
    let sc = scene("tabletop.toml");
    let mut planner = Planner::new(&panda, &sc, PlanOptions::default()).unwrap();
    let mut start = JointState::at_rest(&ready());
    start.qd[0] = 1.0;
    start.qd[3] = -0.5;
    start.qdd[1] = 2.0;
    let mut goal = ready();
    goal[0] = -0.5;
    let plan = planner.plan_to_config(&start, &goal).unwrap();
    assert_valid(&plan.trajectory, &sc, &planner, &start, &goal);
}

#[test]
fn failures_are_typed() {
    let panda = astra_robots::panda();
    let sc = scene("tabletop.toml");
    let mut planner = Planner::new(&panda, &sc, PlanOptions::default()).unwrap();
    let start = JointState::at_rest(&ready());
    // A goal with the hand in the table.
    let mut low = ready();
    low[1] = 1.2;
    low[3] = -1.0;
    assert!(matches!(
        planner.plan_to_config(&start, &low),
        Err(PlanError::GoalInCollision { .. })
    ));
    assert!(matches!(
        planner.plan_to_config(&JointState::at_rest(&low), &ready()),
        Err(PlanError::StartInCollision { .. })
    ));
    let mut nan = ready();
    nan[4] = f64::NAN;
    assert!(matches!(
        planner.plan_to_config(&start, &nan),
        Err(PlanError::Trajectory(_))
    ));
    let mut outside = ready();
    outside[3] = 0.5;
    assert!(matches!(
        planner.plan_to_config(&start, &outside),
        Err(PlanError::Trajectory(_))
    ));
    // An unreachable pose.
    let far = nalgebra::IsometryMatrix3::translation(2.0, 0.0, 0.3);
    assert!(matches!(
        planner.plan_to_pose(&start, &far),
        Err(PlanError::Ik(_))
    ));
    // No time to search around the wall.
    let (sc, _, _) = wall_scene();
    let quick = PlanOptions {
        max_planning_time: Duration::from_micros(1),
        ..PlanOptions::default()
    };
    let mut planner = Planner::new(&panda, &sc, quick).unwrap();
    let (_, a, b) = wall_scene();
    assert!(matches!(
        planner.plan_to_config(&JointState::at_rest(&a), &b),
        Err(PlanError::NoPath { .. })
    ));
}
