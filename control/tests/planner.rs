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
    // No nodes to search around the wall with, or no time (the opt-in deadline).
    let (sc, a, b) = wall_scene();
    let few = PlanOptions {
        max_nodes: 3,
        ..PlanOptions::default()
    };
    let mut planner = Planner::new(&panda, &sc, few).unwrap();
    assert!(matches!(
        planner.plan_to_config(&JointState::at_rest(&a), &b),
        Err(PlanError::NoPath { nodes }) if (3..100).contains(&nodes)
    ));
    let quick = PlanOptions {
        deadline: Some(Duration::from_micros(1)),
        ..PlanOptions::default()
    };
    let mut planner = Planner::new(&panda, &sc, quick).unwrap();
    assert!(matches!(
        planner.plan_to_config(&JointState::at_rest(&a), &b),
        Err(PlanError::Deadline { .. })
    ));
}

/// A plan's targets (waypoints with their via velocities) chained through the Controller on a
/// perfect plant follow the planned motion: every command lies within 1 mrad of the
/// trajectory (its samples every 0.1 ms; the re-planned segments may share the synchronised
/// duration out differently among the joints that do not limit it: 0.7 mrad here), the arm ends at rest at the goal, and it takes the
/// plan's time plus at most two ticks per target (each target is reached on a tick
/// boundary, and the next segment starts on the tick after).
/// For an RRT-Connect path around a wall (via velocities) and a Cartesian line (2 mm
/// waypoints).
#[test]
fn chaining_a_plans_targets_through_the_controller_follows_the_plan() {
    use astra_control::controller::{Command, ControlStatus, Controller, ControllerOptions};
    let panda = astra_robots::panda();
    let (sc, a, b) = wall_scene();
    let mut planner = Planner::new(&panda, &sc, PlanOptions::default()).unwrap();
    let around = planner
        .plan_to_config(&JointState::at_rest(&a), &b)
        .unwrap();
    assert!(matches!(around.kind, PlanKind::Sampled { .. }));
    let table = scene("tabletop.toml");
    let mut on_table = Planner::new(&panda, &table, PlanOptions::default()).unwrap();
    let line = on_table.cartesian(&ready(), 0.1).unwrap();
    assert!(matches!(line.kind, PlanKind::Cartesian));
    for (what, plan, scene) in [("around the wall", around, &sc), ("the line", line, &table)] {
        assert!(
            plan.targets.len() >= 2,
            "{what}: {} targets",
            plan.targets.len()
        );
        let samples = plan.trajectory.samples(0.0001);
        let mut ctl = Controller::new(&panda, scene, ControllerOptions::default()).unwrap();
        let mut state = JointState::at_rest(&plan.path[0]);
        let mut cmd = Command::new(panda.nq());
        let mut next = 0;
        ctl.set_target(&plan.targets[0]).unwrap();
        let mut ticks = 0usize;
        let mut worst: f64 = 0.0;
        loop {
            ctl.tick(&state, &mut cmd).unwrap();
            ticks += 1;
            state.q.clone_from(&cmd.q);
            state.qd.clone_from(&cmd.qd);
            state.qdd.clone_from(&cmd.qdd);
            if cmd.status == ControlStatus::Reached {
                if next + 1 == plan.targets.len() {
                    break;
                }
                next += 1;
                ctl.set_target(&plan.targets[next]).unwrap();
            }
            assert!(
                !matches!(cmd.status, ControlStatus::Stopping(_)),
                "{what}: {:?}",
                cmd.status
            );
            let nearest = samples
                .iter()
                .map(|p| {
                    (0..7)
                        .map(|d| (p.q[d] - cmd.q[d]).abs())
                        .fold(0.0, f64::max)
                })
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(nearest);
            assert!(ticks < 100_000, "{what}: never reached");
        }
        assert!(worst < 1e-3, "{what}: {worst} rad off the plan");
        let goal = plan.targets.last().unwrap();
        for d in 0..7 {
            assert!((state.q[d] - goal.q[d]).abs() < 1e-9, "{what}: joint {d}");
        }
        let planned = plan.trajectory.duration();
        let took = ticks as f64 * 0.001;
        assert!(
            took >= planned - 0.002 && took <= planned + 0.002 * (plan.targets.len() + 1) as f64,
            "{what}: {took} s for a {planned} s plan of {} targets",
            plan.targets.len()
        );
    }
}

/// One planner per episode: a planner reset to another scene and limit scale plans what a new
/// planner for them plans (the wall scene's RRT-Connect path, its timing and targets), after
/// it planned in the clutter at another scale with an object attached; its checker then holds
/// the new scene's bodies, nothing attached, and answers like a new checker along the way. A
/// scale outside (0, 1] is refused and changes nothing.
#[test]
fn a_reset_planner_plans_as_a_new_one() {
    let panda = astra_robots::panda();
    let (wall, a, b) = wall_scene();
    let clutter = scene("clutter.toml");
    let options = |s| PlanOptions {
        limit_scale: s,
        ..PlanOptions::default()
    };
    let mut reused = Planner::new(&panda, &clutter, options(0.3)).unwrap();
    let start = JointState::at_rest(&ready());
    let mut up = ready();
    up[3] = -1.8;
    reused.plan_to_config(&start, &up).unwrap();
    let object = clutter.objects[0].name.clone();
    reused
        .checker_mut()
        .attach(&object, "panda_hand", &ready())
        .unwrap();
    assert_eq!(reused.checker().attached_names(), &[object]);

    reused.reset(&wall, 0.6).unwrap();
    let mut fresh = Planner::new(&panda, &wall, options(0.6)).unwrap();
    assert!(reused.checker().attached_names().is_empty());
    assert_eq!(
        reused.checker().scene_names(),
        fresh.checker().scene_names()
    );
    assert_eq!(reused.options(), fresh.options());
    let (mut d1, mut d2) = (reused.checker().data(), fresh.checker().data());
    for k in 0..=40 {
        let s = f64::from(k) / 40.0;
        let q: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x + s * (y - x)).collect();
        assert_eq!(
            reused.checker().first_collision(&mut d1, &q).unwrap(),
            fresh.checker().first_collision(&mut d2, &q).unwrap(),
            "at {s}"
        );
    }
    let from = JointState::at_rest(&a);
    let (p, q) = (
        reused.plan_to_config(&from, &b).unwrap(),
        fresh.plan_to_config(&from, &b).unwrap(),
    );
    assert!(matches!(p.kind, PlanKind::Sampled { .. }), "{:?}", p.kind);
    assert_eq!(p.path, q.path);
    assert_eq!(p.targets, q.targets);
    assert_eq!(p.trajectory.duration(), q.trajectory.duration());

    // A reset at the same scale keeps its generator: after a plan in the clutter at 0.6, the
    // wall's plan again.
    reused.reset(&clutter, 0.6).unwrap();
    reused.plan_to_config(&start, &up).unwrap();
    reused.reset(&wall, 0.6).unwrap();
    let again = reused.plan_to_config(&from, &b).unwrap();
    assert_eq!((again.path, again.targets), (q.path, q.targets));

    assert!(reused.reset(&clutter, 1.5).is_err());
    assert_eq!(reused.options().limit_scale, 0.6);
    assert_eq!(
        reused.checker().scene_names(),
        fresh.checker().scene_names()
    );
}
