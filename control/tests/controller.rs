//! The tracking controller: every command within limits and jerk-continuous under random goal
//! switches, safe stops before collisions, typed input errors.

mod common;
use common::*;

use std::path::Path;

use astra_control::controller::{
    Command, ControlError, ControlStatus, Controller, ControllerOptions, StopReason,
    stopping_distance,
};
use astra_control::trajectory::{JointState, KinematicLimits};
use astra_control::{CollisionChecker, Scene};
use proptest::prelude::*;

/// A command is feasible: within position, velocity and acceleration limits, and reachable
/// from the previous one within the jerk limit.
fn assert_feasible(
    prev: &Command,
    cmd: &Command,
    l: &KinematicLimits,
    dt: f64,
) -> Result<(), String> {
    for (i, &d) in l.dofs.iter().enumerate() {
        let tol = 1e-9;
        if cmd.q[d] < l.lower[i] - tol || cmd.q[d] > l.upper[i] + tol {
            return Err(format!("q[{d}] = {} ({:?})", cmd.q[d], cmd.status));
        }
        if cmd.qd[d].abs() > l.velocity[i] * (1.0 + tol) {
            return Err(format!("qd[{d}] = {}", cmd.qd[d]));
        }
        if cmd.qdd[d].abs() > l.acceleration[i] * (1.0 + tol) {
            return Err(format!("qdd[{d}] = {}", cmd.qdd[d]));
        }
        let jerk = (cmd.qdd[d] - prev.qdd[d]) / dt;
        if jerk.abs() > l.jerk[i] * (1.0 + 1e-6) {
            return Err(format!("jerk[{d}] = {jerk} ({:?})", cmd.status));
        }
    }
    Ok(())
}

fn goal_strategy() -> impl Strategy<Value = Vec<f64>> {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    (0..7).map(|i| lo[i]..=hi[i]).collect::<Vec<_>>()
}

/// A perfectly tracking robot under random goal switches at random ticks: every command is
/// feasible, commands while tracking are collision-free, and braking ends at rest.
fn goal_switches(goals: &[Vec<f64>], switch_at: &[usize]) -> Result<(), TestCaseError> {
    let panda = astra_robots::panda();
    let scene = Scene::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml"),
    )
    .unwrap();
    let checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    let mut ctl = Controller::new(&panda, &scene, ControllerOptions::default()).unwrap();
    let dt = ctl.dt();
    let limits = ctl.limits().clone();
    let mut state = JointState::at_rest(&ready());
    let mut prev = Command::new(panda.nq());
    prev.q.clone_from(&state.q);
    let mut cmd = Command::new(panda.nq());
    let mut accepted = 0;
    let mut fastest: f64 = 0.0;
    for (g, wait) in goals.iter().zip(switch_at) {
        let mut goal = ready();
        goal[..7].copy_from_slice(g);
        if ctl.set_goal(&goal).is_ok() {
            accepted += 1;
        }
        for _ in 0..*wait {
            ctl.tick(&state, &mut cmd).unwrap();
            assert_feasible(&prev, &cmd, &limits, dt).map_err(TestCaseError::fail)?;
            if matches!(cmd.status, ControlStatus::Tracking | ControlStatus::Reached) {
                prop_assert!(!checker.in_collision(&mut data, &cmd.q).unwrap());
            }
            fastest = cmd.qd.iter().fold(fastest, |m, v| m.max(v.abs()));
            state.q.clone_from(&cmd.q);
            state.qd.clone_from(&cmd.qd);
            state.qdd.clone_from(&cmd.qdd);
            std::mem::swap(&mut prev, &mut cmd);
        }
    }
    // Then stop: braking reaches rest within limits.
    ctl.stop();
    for _ in 0..2000 {
        ctl.tick(&state, &mut cmd).unwrap();
        assert_feasible(&prev, &cmd, &limits, dt).map_err(TestCaseError::fail)?;
        state.q.clone_from(&cmd.q);
        state.qd.clone_from(&cmd.qd);
        state.qdd.clone_from(&cmd.qdd);
        std::mem::swap(&mut prev, &mut cmd);
    }
    prop_assert!(
        matches!(prev.status, ControlStatus::Stopped(StopReason::Requested)),
        "{:?}",
        prev.status
    );
    prop_assert!(state.qd.iter().all(|v| *v == 0.0));
    prop_assert!(
        accepted == 0 || fastest > 0.1,
        "the arm moved (fastest joint {fastest} rad/s)"
    );
    Ok(())
}

proptest! {
    #![proptest_config(config(500, 0xC71))]

    #[test]
    fn random_goal_switches_never_give_an_infeasible_command(
        goals in prop::collection::vec(goal_strategy(), 4),
        switch_at in prop::collection::vec(1usize..400, 4),
    ) {
        goal_switches(&goals, &switch_at)?;
    }

    /// The stopping-distance bound holds: braking with ruckig never travels farther.
    #[test]
    fn stopping_distance_bounds_braking(v in -2.0..2.0f64, a in -10.0..10.0f64) {
        let panda = astra_robots::panda();
        let l = KinematicLimits::new(&panda, &[0], 1.0).unwrap();
        let mut generator = astra_control::trajectory::TrajectoryGenerator::with_limits(1, l.clone()).unwrap();
        let start = JointState { q: vec![0.0], qd: vec![v], qdd: vec![a.clamp(-l.acceleration[0], l.acceleration[0])] };
        let stop = generator.brake(&start).unwrap();
        let travelled = stop.samples(0.0005).iter().map(|p| p.q[0].abs()).fold(0.0, f64::max);
        let bound = stopping_distance(v, start.qdd[0], l.acceleration[0], l.jerk[0]);
        prop_assert!(travelled <= bound + 1e-12, "travelled {} bound {}", travelled, bound);
    }
}

#[test]
fn stops_before_a_wall_and_holds() {
    let panda = astra_robots::panda();
    // Both configurations are free, the motion between them sweeps the arm through the wall.
    let (scene, a, b) = wall_scene();
    let checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    assert!(!checker.motion_is_valid(&mut data, &a, &b, 0.005).unwrap());
    let mut ctl = Controller::new(&panda, &scene, ControllerOptions::default()).unwrap();
    ctl.set_goal(&b).unwrap();
    let mut state = JointState::at_rest(&a);
    let mut cmd = Command::new(panda.nq());
    let mut stopped = false;
    for _ in 0..4000 {
        ctl.tick(&state, &mut cmd).unwrap();
        assert!(
            !checker.in_collision(&mut data, &cmd.q).unwrap(),
            "{:?}",
            cmd.status
        );
        state.q.clone_from(&cmd.q);
        state.qd.clone_from(&cmd.qd);
        state.qdd.clone_from(&cmd.qdd);
        if let ControlStatus::Stopped(StopReason::Collision { b, .. }) = &cmd.status {
            assert_eq!(b, "wall");
            stopped = true;
        }
    }
    assert!(
        stopped,
        "the controller should stop before the wall: {:?}",
        cmd.status
    );
    assert!(state.qd.iter().all(|v| *v == 0.0));
    // Holding: a new free goal on this side gets it moving again.
    ctl.set_goal(&a).unwrap();
    for _ in 0..4000 {
        ctl.tick(&state, &mut cmd).unwrap();
        state.q.clone_from(&cmd.q);
        state.qd.clone_from(&cmd.qd);
        state.qdd.clone_from(&cmd.qdd);
    }
    assert_eq!(cmd.status, ControlStatus::Reached);
}

/// The look-ahead (on by default) starts braking while the stop is still free: before the
/// wall, earlier than a controller that checks only each command itself
/// (`set_look_ahead(false)`, what the executor does for a tick re-planned from a pushed state).
#[test]
fn the_look_ahead_brakes_earlier_than_checking_the_command_alone() {
    let panda = astra_robots::panda();
    let (scene, a, b) = wall_scene();
    let first_stop = |look_ahead: bool| {
        let mut ctl = Controller::new(&panda, &scene, ControllerOptions::default()).unwrap();
        ctl.set_look_ahead(look_ahead);
        ctl.set_goal(&b).unwrap();
        let mut state = JointState::at_rest(&a);
        let mut cmd = Command::new(panda.nq());
        for k in 0..4000 {
            ctl.tick(&state, &mut cmd).unwrap();
            if matches!(
                cmd.status,
                ControlStatus::Stopping(StopReason::Collision { .. })
            ) {
                return k;
            }
            state.q.clone_from(&cmd.q);
            state.qd.clone_from(&cmd.qd);
            state.qdd.clone_from(&cmd.qdd);
        }
        panic!("no stop (look-ahead {look_ahead})");
    };
    let (with, without) = (first_stop(true), first_stop(false));
    assert!(
        with + 20 < without,
        "braking at tick {with} with the look-ahead, {without} without"
    );
}

#[test]
fn bad_inputs() {
    let panda = astra_robots::panda();
    assert!(matches!(
        Controller::new(
            &panda,
            &Scene::default(),
            ControllerOptions {
                dt: 0.0,
                ..ControllerOptions::default()
            }
        ),
        Err(ControlError::Period(_))
    ));
    let mut ctl = Controller::new(&panda, &Scene::default(), ControllerOptions::default()).unwrap();
    let mut cmd = Command::new(panda.nq());
    let mut bad = JointState::at_rest(&ready());
    bad.qd[2] = f64::NAN;
    assert!(matches!(
        ctl.tick(&bad, &mut cmd),
        Err(ControlError::BadInput { .. })
    ));
    let mut outside = ready();
    outside[3] = 0.3;
    assert!(matches!(ctl.set_goal(&outside), Err(ControlError::Goal(_))));
    assert!(matches!(
        ctl.set_goal(&[0.0; 3]),
        Err(ControlError::BadInput { .. })
    ));
    // Idle without a goal: holds the measured configuration.
    let rest = JointState::at_rest(&ready());
    ctl.tick(&rest, &mut cmd).unwrap();
    assert_eq!(cmd.status, ControlStatus::Idle);
    assert_eq!(cmd.q, rest.q);
}

proptest! {
    #![proptest_config(config(100_000, 0xC72))]
    #[test]
    #[ignore = "long run: cargo test --release -p astra-control --test controller -- --ignored"]
    fn random_goal_switches_long(
        goals in prop::collection::vec(goal_strategy(), 4),
        switch_at in prop::collection::vec(1usize..400, 4),
    ) {
        goal_switches(&goals, &switch_at)?;
    }
}
