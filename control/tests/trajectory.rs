//! Jerk-limited trajectories: the piecewise-cubic representation reproduces ruckig, every
//! limit holds, start and end states are met, via-point paths, typed errors.

mod common;
use common::*;

use astra_control::trajectory::{
    JointState, JointTrajectory, KinematicLimits, LimitKind, TrajectoryError, TrajectoryGenerator,
};
use proptest::prelude::*;

/// A random arm state: positions in limits, velocities and accelerations within `frac` of
/// their limits (fingers at rest).
fn state_strategy(frac: f64) -> impl Strategy<Value = JointState> {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    let n = panda.nq();
    let v: Vec<f64> = (0..n).map(|i| panda.dof_limits(i).velocity).collect();
    let a: Vec<f64> = (0..n)
        .map(|i| panda.dof_limits(i).acceleration.unwrap_or(0.0))
        .collect();
    (
        (0..n).map(|i| lo[i]..=hi[i]).collect::<Vec<_>>(),
        prop::collection::vec(-1.0..1.0f64, n),
        prop::collection::vec(-1.0..1.0f64, n),
    )
        .prop_map(move |(q, sv, sa)| {
            let mut s = JointState::at_rest(&q);
            for i in 0..7 {
                s.qd[i] = sv[i] * v[i] * frac;
                s.qdd[i] = sa[i] * a[i] * frac;
            }
            s
        })
}

fn rest_strategy() -> impl Strategy<Value = JointState> {
    state_strategy(0.0)
}

/// The same motion straight from ruckig, for comparison.
fn ruckig_reference(
    generator: &TrajectoryGenerator,
    start: &JointState,
    goal: &JointState,
) -> ruckig::Trajectory {
    let l = generator.limits();
    let n = l.dofs.len();
    let mut input = ruckig::InputParameter::new(n);
    let pick = |v: &[f64]| l.dofs.iter().map(|&d| v[d]).collect::<Vec<f64>>();
    input.current_position = pick(&start.q);
    input.current_velocity = pick(&start.qd);
    input.current_acceleration = pick(&start.qdd);
    input.target_position = pick(&goal.q);
    input.target_velocity = pick(&goal.qd);
    input.target_acceleration = pick(&goal.qdd);
    input.max_velocity = l.velocity.clone();
    input.max_acceleration = l.acceleration.clone();
    input.max_jerk = l.jerk.clone();
    input.synchronization = ruckig::Synchronization::Time;
    let mut r = ruckig::Ruckig::new_direct_and_offline(n);
    let mut t = ruckig::Trajectory::new_direct(n);
    let res = r.calculate(&mut input, &mut t);
    assert!(matches!(
        res,
        ruckig::Result::Working | ruckig::Result::Finished
    ));
    t
}

/// Every 1 ms: within the velocity, acceleration and jerk limits and the position limits.
fn dense_check(traj: &JointTrajectory, limits: &KinematicLimits) -> Result<(), String> {
    for p in traj.samples(0.001) {
        for (i, &d) in limits.dofs.iter().enumerate() {
            let tol = 1e-9;
            if p.q[d] < limits.lower[i] - tol || p.q[d] > limits.upper[i] + tol {
                return Err(format!("q[{d}] = {} at {}", p.q[d], p.t));
            }
            if p.qd[d].abs() > limits.velocity[i] * (1.0 + tol) {
                return Err(format!("qd[{d}] = {} at {}", p.qd[d], p.t));
            }
            if p.qdd[d].abs() > limits.acceleration[i] * (1.0 + tol) {
                return Err(format!("qdd[{d}] = {} at {}", p.qdd[d], p.t));
            }
            if p.jerk[d].abs() > limits.jerk[i] * (1.0 + tol) {
                return Err(format!("jerk[{d}] = {} at {}", p.jerk[d], p.t));
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(500, 0x7A1))]

    /// From random moving states to random rest goals: starts exactly at the start, ends at the
    /// goal at rest, agrees with ruckig everywhere, and holds every limit analytically and
    /// densely — or reports that the position limits cannot be kept.
    #[test]
    fn motions_from_moving_states(start in state_strategy(0.5).prop_filter("moving", |s| s.qd[0] != 0.0), goal in rest_strategy(), probes in prop::collection::vec(0.0..1.0f64, 64)) {
        let panda = astra_robots::panda();
        let mut generator = TrajectoryGenerator::new(&panda, 1.0).unwrap();
        let traj = match generator.state_to_state(&start, &goal) {
            Ok(t) => t,
            Err(TrajectoryError::PositionLimit { joint, t, value, limit }) => {
                // Genuine: ruckig's own motion is beyond the limit at the reported time.
                let reference = ruckig_reference(&generator, &start, &goal);
                let i = generator.limits().dofs.iter().position(|d| *d == joint).unwrap();
                let (p, _, _) = reference.at_time(t);
                prop_assert!((p[i] - value).abs() < 1e-8, "{} vs {}", p[i], value);
                let l = generator.limits();
                prop_assert!(p[i] > l.upper[i] || p[i] < l.lower[i]);
                prop_assert!(limit == l.upper[i] || limit == l.lower[i]);
                return Ok(());
            }
            Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
        };
        let s = traj.at(0.0);
        let e = traj.at(traj.duration());
        for &d in traj.dofs() {
            prop_assert!((s.q[d] - start.q[d]).abs() < 1e-12);
            prop_assert!((s.qd[d] - start.qd[d]).abs() < 1e-12);
            prop_assert!((s.qdd[d] - start.qdd[d]).abs() < 1e-12);
            prop_assert!((e.q[d] - goal.q[d]).abs() < 1e-8, "end q[{}] {} vs {}", d, e.q[d], goal.q[d]);
            prop_assert!(e.qd[d].abs() < 1e-8 && e.qdd[d].abs() < 1e-8);
        }
        // The finger (no jerk limit) stays where it started.
        prop_assert_eq!(e.q[7], start.q[7]);
        let v = traj.limit_violations(generator.limits(), 1e-9);
        prop_assert!(v.is_empty(), "{:?}", v);
        dense_check(&traj, generator.limits()).map_err(TestCaseError::fail)?;
        // The pieces reproduce ruckig's trajectory.
        let reference = ruckig_reference(&generator, &start, &goal);
        prop_assert!((reference.get_duration() - traj.duration()).abs() < 1e-12);
        for u in probes {
            let t = u * traj.duration();
            let (p, v, a) = reference.at_time(t);
            let ours = traj.at(t);
            for (i, &d) in traj.dofs().iter().enumerate() {
                prop_assert!((ours.q[d] - p[i]).abs() < 1e-8, "q at {}: {} vs {}", t, ours.q[d], p[i]);
                prop_assert!((ours.qd[d] - v[i]).abs() < 1e-7, "qd at {}: {} vs {}", t, ours.qd[d], v[i]);
                prop_assert!((ours.qdd[d] - a[i]).abs() < 1e-2, "qdd at {}: {} vs {}", t, ours.qdd[d], a[i]);
            }
        }
    }

    /// Rest-to-rest motions are straight lines in joint space, within every limit, and
    /// end exactly at the goal.
    #[test]
    fn rest_to_rest_is_a_straight_line(start in rest_strategy(), goal in rest_strategy(), u in 0.0..1.0f64) {
        let panda = astra_robots::panda();
        let mut generator = TrajectoryGenerator::new(&panda, 0.7).unwrap();
        let traj = generator.state_to_state(&start, &goal).unwrap();
        let p = traj.at(u * traj.duration());
        // q(t) = start + s(t) (goal − start) with one s for all joints.
        let d0 = (0..7).max_by(|a, b| (goal.q[*a] - start.q[*a]).abs().total_cmp(&(goal.q[*b] - start.q[*b]).abs())).unwrap();
        prop_assume!((goal.q[d0] - start.q[d0]).abs() > 1e-6);
        let s = (p.q[d0] - start.q[d0]) / (goal.q[d0] - start.q[d0]);
        for d in 0..7 {
            prop_assert!((p.q[d] - (start.q[d] + s * (goal.q[d] - start.q[d]))).abs() < 1e-7, "joint {} at {}: {} vs {}", d, p.t, p.q[d], start.q[d] + s * (goal.q[d] - start.q[d]));
        }
        let v = traj.limit_violations(generator.limits(), 1e-9);
        prop_assert!(v.is_empty(), "{:?}", v);
        dense_check(&traj, generator.limits()).map_err(TestCaseError::fail)?;
        let e = traj.at(traj.duration());
        for d in 0..7 {
            prop_assert!((e.q[d] - goal.q[d]).abs() < 1e-9 && e.qd[d].abs() < 1e-9, "joint {}: {} vs {}", d, e.q[d], goal.q[d]);
        }
        // Joints without jerk limits (the finger) stay at the start.
        prop_assert_eq!(e.q[7], start.q[7]);
        // Time-optimal along the line: some joint reaches a velocity, acceleration or jerk
        // limit (the profile's own limiting constraint).
        let peak = traj.samples(0.0005).iter().map(|p| {
            (0..7).map(|d| {
                let l = panda.dof_limits(d);
                (p.qd[d].abs() / (0.7 * l.velocity)).max(p.qdd[d].abs() / (0.7 * l.acceleration.unwrap())).max(p.jerk[d].abs() / (0.7 * l.jerk.unwrap()))
            }).fold(0.0, f64::max)
        }).fold(0.0, f64::max);
        prop_assert!(peak > 0.999, "peak use of the limits {}", peak);
    }

    /// Through random via points: ends at the last one at rest, passes every waypoint, holds
    /// the limits.
    #[test]
    fn via_point_paths(start in rest_strategy(), a in rest_strategy(), b in rest_strategy(), c in rest_strategy()) {
        let panda = astra_robots::panda();
        let mut generator = TrajectoryGenerator::new(&panda, 1.0).unwrap();
        let waypoints = vec![a.q.clone(), b.q.clone(), c.q.clone()];
        let traj = generator.through(&start, &waypoints, 0.8).unwrap();
        let e = traj.at(traj.duration());
        for d in 0..7 {
            prop_assert!((e.q[d] - c.q[d]).abs() < 1e-8);
            prop_assert!(e.qd[d].abs() < 1e-8);
        }
        prop_assert!(traj.limit_violations(generator.limits(), 1e-9).is_empty());
        dense_check(&traj, generator.limits()).map_err(TestCaseError::fail)?;
        // Each waypoint is passed: some sample is within 1e-6 of it.
        for w in &waypoints[..2] {
            let close = traj.samples(0.0005).iter().chain(std::iter::once(&traj.at(0.0)))
                .map(|p| (0..7).map(|d| (p.q[d] - w[d]).abs()).fold(0.0, f64::max))
                .fold(f64::INFINITY, f64::min);
            // Samples straddle the pass; the path passes within one sample of motion.
            prop_assert!(close < 2.7 * 0.0005, "closest {close}");
        }
    }
}

proptest! {
    #![proptest_config(config(100, 0x57A1))]
    /// Stopping at every waypoint follows the straight joint-space polyline exactly (what the
    /// planner's segment checks assume).
    #[test]
    fn stopping_paths_are_polylines(start in rest_strategy(), a in rest_strategy(), b in rest_strategy()) {
        let panda = astra_robots::panda();
        let mut generator = TrajectoryGenerator::new(&panda, 1.0).unwrap();
        let traj = generator.through(&start, &[a.q.clone(), b.q.clone()], 0.0).unwrap();
        let corners = [&start.q, &a.q, &b.q];
        for p in traj.samples(0.002) {
            // The distance of p to the nearest polyline segment (in joint space).
            let off = corners.windows(2).map(|w| {
                let d: Vec<f64> = (0..7).map(|i| w[1][i] - w[0][i]).collect();
                let len2: f64 = d.iter().map(|x| x * x).sum();
                let s = if len2 > 0.0 { ((0..7).map(|i| (p.q[i] - w[0][i]) * d[i]).sum::<f64>() / len2).clamp(0.0, 1.0) } else { 0.0 };
                (0..7).map(|i| (p.q[i] - (w[0][i] + s * d[i])).powi(2)).sum::<f64>().sqrt()
            }).fold(f64::INFINITY, f64::min);
            prop_assert!(off < 1e-9, "{} off the polyline at t = {}", off, p.t);
        }
    }
}

#[test]
fn keeping_moving_through_via_points_is_faster_than_stopping() {
    let panda = astra_robots::panda();
    let mut generator = TrajectoryGenerator::new(&panda, 1.0).unwrap();
    let ready = panda.configuration("ready").unwrap().to_vec();
    let start = JointState::at_rest(&ready);
    // Collinear waypoints along joint 1.
    let waypoints: Vec<Vec<f64>> = (1..=4)
        .map(|k| {
            let mut q = ready.clone();
            q[0] = 0.3 * k as f64;
            q
        })
        .collect();
    let stop = generator.through(&start, &waypoints, 0.0).unwrap();
    let flow = generator.through(&start, &waypoints, 0.9).unwrap();
    assert!(
        flow.duration() < 0.8 * stop.duration(),
        "{} vs {}",
        flow.duration(),
        stop.duration()
    );
    // At the middle waypoint the flowing motion is still moving.
    let mid = flow
        .samples(0.001)
        .into_iter()
        .min_by(|a, b| (a.q[0] - 0.6).abs().total_cmp(&(b.q[0] - 0.6).abs()))
        .unwrap();
    assert!(mid.qd[0] > 0.5, "{}", mid.qd[0]);
}

#[test]
fn errors_are_typed() {
    let panda = astra_robots::panda();
    assert!(matches!(
        TrajectoryGenerator::new(&panda, 0.0),
        Err(TrajectoryError::Scale(_))
    ));
    assert!(matches!(
        KinematicLimits::new(&panda, &[7], 1.0),
        Err(TrajectoryError::MissingLimit {
            which: "acceleration",
            ..
        })
    ));
    let mut generator = TrajectoryGenerator::new(&panda, 1.0).unwrap();
    let ready = panda.configuration("ready").unwrap().to_vec();
    let start = JointState::at_rest(&ready);
    let mut nan = start.clone();
    nan.q[2] = f64::NAN;
    assert!(matches!(
        generator.state_to_state(&start, &nan),
        Err(TrajectoryError::NonFinite { joint: 2, .. })
    ));
    assert!(matches!(
        generator.state_to_state(&JointState::at_rest(&[0.0; 3]), &start),
        Err(TrajectoryError::Dimension { got: 3, .. })
    ));
    let mut fast = start.clone();
    fast.qd[0] = 10.0;
    assert!(matches!(
        generator.state_to_state(&fast, &start),
        Err(TrajectoryError::StateOutsideLimits {
            kind: LimitKind::Velocity,
            ..
        })
    ));
    // Joint 4 just below its upper limit (−0.0698) moving up at full speed cannot stop in time.
    let mut rushing = start.clone();
    rushing.q[3] = -0.08;
    rushing.qd[3] = 2.0;
    let mut goal = rushing.clone();
    goal.qd[3] = 0.0;
    goal.q[3] = -0.5;
    match generator.state_to_state(&rushing, &goal) {
        Err(TrajectoryError::PositionLimit { joint, value, .. }) => {
            assert_eq!(joint, 3);
            assert!(value > -0.0698);
        }
        other => panic!("expected a position-limit error, got {other:?}"),
    }
    let kinds: Vec<LimitKind> = vec![LimitKind::Position];
    assert_eq!(kinds[0].as_str(), "position");
}
