//! Differential-IK QP: limits hold on every step, collision distances stay above the safety
//! distance, the solver is re-used, failures fall back to braking.

mod common;
use common::*;

use astra_control::diffik::{
    AccelerationLimit, CollisionAvoidance, DiffIk, FallbackReason, FrameTask, PostureTask,
    StepLimits, StepStatus,
};
use astra_control::{CollisionChecker, IkError, Scene};
use proptest::prelude::*;

proptest! {
    #![proptest_config(config(200, 0xD1F))]

    /// From random states with random previous velocities, one step keeps velocity and
    /// acceleration within limits, and position limits whenever braking can still honour them.
    #[test]
    fn every_step_respects_the_limits(q in q_strategy(), goal in q_strategy(),
                                      v_frac in prop::collection::vec(-1.0..1.0f64, 8)) {
        let panda = astra_robots::panda();
        let mut ik = DiffIk::for_frame(&panda, "panda_hand_tcp").unwrap();
        let dt = 0.01;
        let v_prev: Vec<f64> = (0..panda.nq()).map(|i| v_frac[i] * panda.dof_limits(i).velocity).collect();
        let task = FrameTask { frame: panda.tcp().unwrap(), target: tcp_pose(&goal), weights: [1.0; 6], gain: 1.0 };
        let limits = StepLimits {
            acceleration: Some(AccelerationLimit { previous_velocity: v_prev.clone(), scale: 1.0 }),
            ..StepLimits::default()
        };
        let mut dq = vec![0.0; panda.nq()];
        let status = ik.step(&q, dt, &[task], None, 1e-6, &limits, None, &mut dq).unwrap();
        prop_assert!(matches!(status, StepStatus::Solved { .. }), "{:?}", status);
        for &d in ik.dofs() {
            let l = panda.dof_limits(d);
            let v = dq[d] / dt;
            prop_assert!(v.abs() <= l.velocity + 1e-9, "joint {d}: v {v}");
            let a = (v - v_prev[d]) / dt;
            prop_assert!(a.abs() <= l.acceleration.unwrap() * (1.0 + 1e-9), "joint {d}: a {a}");
            // Braking can keep the position limits when the acceleration interval reaches them.
            let amax = l.acceleration.unwrap();
            let can_brake = (v_prev[d] - amax * dt) * dt <= l.upper - q[d]
                && (v_prev[d] + amax * dt) * dt >= l.lower - q[d];
            if can_brake {
                prop_assert!(q[d] + dq[d] <= l.upper + 1e-9 && q[d] + dq[d] >= l.lower - 1e-9);
            }
        }
        // Joints outside the chain do not move.
        prop_assert_eq!(dq[7], 0.0);
    }
}

#[test]
fn tracking_a_far_target_stays_within_limits_and_converges() {
    let panda = astra_robots::panda();
    let mut ik = DiffIk::for_frame(&panda, "panda_hand_tcp").unwrap();
    let mut goal = ready();
    goal[0] = 1.2;
    goal[1] = 0.4;
    goal[3] = -1.4;
    goal[5] = 2.2;
    let target = tcp_pose(&goal);
    let task = FrameTask {
        frame: panda.tcp().unwrap(),
        target,
        weights: [1.0; 6],
        gain: 0.5,
    };
    // Weighted tasks trade off: the posture's pull leaves a frame error of about
    // w_p k_p |q_p − q| / (k σ²), so it stays small next to the frame task.
    let posture = PostureTask {
        target: ready(),
        weight: 1e-7,
        gain: 0.1,
    };
    let dt = 0.005;
    let mut q = ready();
    let mut v = vec![0.0; panda.nq()];
    let mut dq = vec![0.0; panda.nq()];
    for _ in 0..3000 {
        let limits = StepLimits {
            acceleration: Some(AccelerationLimit {
                previous_velocity: v.clone(),
                scale: 0.5,
            }),
            ..StepLimits::default()
        };
        let status = ik
            .step(
                &q,
                dt,
                std::slice::from_ref(&task),
                Some(&posture),
                1e-6,
                &limits,
                None,
                &mut dq,
            )
            .unwrap();
        assert!(matches!(status, StepStatus::Solved { .. }), "{status:?}");
        for i in 0..panda.nq() {
            q[i] += dq[i];
            v[i] = dq[i] / dt;
        }
        assert!(panda.limit_violations(&q).is_empty(), "{q:?}");
    }
    let reached = tcp_pose(&q);
    assert!(
        (reached.translation.vector - target.translation.vector).norm() < 1e-4,
        "{:?} at {q:?}",
        reached.translation.vector - target.translation.vector
    );
    assert_eq!(
        ik.solver_builds(),
        1,
        "the solver is built once and updated"
    );
}

fn wall_scene() -> Scene {
    // A wall in front of the TCP at `ready` (TCP at x ≈ 0.307, z ≈ 0.487).
    Scene::from_toml_str(
        r#"
        [[obstacle]]
        name = "wall"
        shape = "box"
        size = [0.04, 0.6, 0.6]
        position = [0.45, 0.0, 0.45]
        "#,
        "<wall>",
        None,
    )
    .unwrap()
}

#[test]
fn velocity_damper_keeps_the_safety_distance() {
    let panda = astra_robots::panda();
    let scene = wall_scene();
    let checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    let mut ik = DiffIk::for_frame(&panda, "panda_hand_tcp").unwrap();
    // A target behind the wall.
    let mut target = tcp_pose(&ready());
    target.translation.vector.x = 0.6;
    let task = FrameTask {
        frame: panda.tcp().unwrap(),
        target,
        weights: [1.0; 6],
        gain: 0.5,
    };
    let ca = CollisionAvoidance {
        safety_distance: 0.01,
        influence_distance: 0.08,
        gain: 0.5,
    };
    let limits = StepLimits {
        collision: Some(ca),
        ..StepLimits::default()
    };
    // 500 Hz: steps small enough that the linearised distances stay accurate.
    let dt = 0.002;
    let mut q = ready();
    let mut dq = vec![0.0; panda.nq()];
    let mut prox = Vec::new();
    let mut min_seen = f64::INFINITY;
    let mut constrained = 0;
    for _ in 0..2000 {
        let status = ik
            .step(
                &q,
                dt,
                std::slice::from_ref(&task),
                None,
                1e-6,
                &limits,
                Some((&checker, &mut data)),
                &mut dq,
            )
            .unwrap();
        if let StepStatus::Solved { collision_rows, .. } = status {
            if collision_rows > 0 {
                constrained += 1;
            }
        } else {
            panic!("{status:?}");
        }
        for i in 0..panda.nq() {
            q[i] += dq[i];
        }
        checker.proximities(&mut data, &q, 0.2, &mut prox).unwrap();
        for p in &prox {
            if matches!(p.b, astra_control::Body::Scene(_)) {
                min_seen = min_seen.min(p.distance);
            }
        }
    }
    assert!(
        constrained > 100,
        "the wall constrained {constrained} steps"
    );
    // Linearisation error per step is second order; allow 1 mm below d_s.
    assert!(
        min_seen >= ca.safety_distance - 1e-3,
        "closest approach {min_seen}"
    );
    assert!(!checker.in_collision(&mut data, &q).unwrap());
    // The TCP got close to the wall but not through it.
    let x = tcp_pose(&q).translation.vector.x;
    assert!(x < 0.43 && x > 0.3, "TCP x {x}");
    assert_eq!(ik.solver_builds(), 1);
}

#[test]
fn infeasible_constraints_fall_back_to_braking() {
    let panda = astra_robots::panda();
    let scene = wall_scene();
    let checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    let mut ik = DiffIk::for_frame(&panda, "panda_hand_tcp").unwrap();
    // The hand pushed into the wall, with velocities so small it cannot get out in one step.
    let mut q = ready();
    q[1] = 0.35;
    q[3] = -1.9;
    assert!(checker.in_collision(&mut data, &q).unwrap());
    let task = FrameTask {
        frame: panda.tcp().unwrap(),
        target: tcp_pose(&ready()),
        weights: [1.0; 6],
        gain: 0.5,
    };
    let limits = StepLimits {
        velocity_scale: Some(1e-9),
        collision: Some(CollisionAvoidance::default()),
        ..StepLimits::default()
    };
    let mut dq = vec![1.0; panda.nq()];
    let status = ik
        .step(
            &q,
            0.01,
            &[task],
            None,
            1e-6,
            &limits,
            Some((&checker, &mut data)),
            &mut dq,
        )
        .unwrap();
    assert!(
        matches!(
            status,
            StepStatus::Fallback(FallbackReason::Infeasible | FallbackReason::NotSolved)
        ),
        "{status:?}"
    );
    let (lb, ub) = ik.last_bounds();
    for (k, &d) in ik.dofs().iter().enumerate() {
        assert!(dq[d] >= lb[k] && dq[d] <= ub[k]);
        assert_eq!(dq[d], 0.0f64.clamp(lb[k], ub[k]));
    }
}

#[test]
fn bad_inputs_are_typed_errors() {
    let panda = astra_robots::panda();
    let mut ik = DiffIk::for_frame(&panda, "panda_hand_tcp").unwrap();
    let mut dq = vec![0.0; panda.nq()];
    let mut target = tcp_pose(&ready());
    target.translation.vector.y = f64::NAN;
    let task = FrameTask {
        frame: panda.tcp().unwrap(),
        target,
        weights: [1.0; 6],
        gain: 1.0,
    };
    let limits = StepLimits::default();
    assert_eq!(
        ik.step(
            &ready(),
            0.01,
            std::slice::from_ref(&task),
            None,
            1e-6,
            &limits,
            None,
            &mut dq
        ),
        Err(IkError::NonFiniteTarget)
    );
    assert!(matches!(
        ik.step(&ready(), 0.0, &[], None, 1e-6, &limits, None, &mut dq),
        Err(IkError::InvalidStep(_))
    ));
    let mut nan_q = ready();
    nan_q[0] = f64::NAN;
    let ok_task = FrameTask {
        target: tcp_pose(&ready()),
        ..task
    };
    assert!(matches!(
        ik.step(&nan_q, 0.01, &[ok_task], None, 1e-6, &limits, None, &mut dq),
        Err(IkError::Seed(_))
    ));
    assert!(matches!(
        DiffIk::for_frame(&panda, "nope"),
        Err(IkError::UnknownFrame(_))
    ));
}

#[test]
fn solvers_can_move_between_threads() {
    fn assert_send<T: Send>() {}
    assert_send::<DiffIk>();
    assert_send::<astra_control::PoseIk>();
    assert_send::<CollisionChecker>();
}
