//! The executor against the simulator (not a perfect plant): planned motions through the
//! 1 kHz Controller track within 2 mrad at the runner's speeds, a new plan taken mid-motion
//! is followed without stopping, and an obstacle put into the path after planning ends in a
//! safe stop before contact. Every run has a 30 s limit of simulated time: a motion that
//! never ends fails as `TimedOut` instead of hanging.

use astra_control::controller::StopReason;
use astra_control::planner::{PlanOptions, Planner};
use astra_control::trajectory::JointState;
use astra_control::{CollisionChecker, Scene};
use astra_physics::{Sim, SimOptions};
use astra_scenarios::episode::FREE_SPEED;
use astra_scenarios::executor::{Executor, ExecutorOptions, MotionEnd};
use nalgebra::{IsometryMatrix3, Translation3, Vector3};

mod common;
use common::{setup, suite};

fn options() -> ExecutorOptions {
    ExecutorOptions {
        limit_scale: FREE_SPEED,
        ..ExecutorOptions::default()
    }
}

fn planner(scene: &Scene) -> Planner {
    Planner::new(
        &astra_robots::panda(),
        scene,
        PlanOptions {
            limit_scale: FREE_SPEED,
            ..PlanOptions::default()
        },
    )
    .unwrap()
}

/// The TCP pose `dz` over the target of a drawn tabletop episode, pointing down.
fn over_target(scene: &Scene, target: &str, dz: f64) -> IsometryMatrix3<f64> {
    let p = scene.body(target).unwrap().pose.translation.vector;
    IsometryMatrix3::from_parts(
        Translation3::from(Vector3::new(p.x, p.y, p.z + dz)),
        nalgebra::Rotation3::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
    )
}

fn sim_at(scene: &Scene, q: &[f64]) -> Sim {
    Sim::new(&astra_robots::panda(), scene, q, &SimOptions::default()).unwrap()
}

fn max_abs_diff(a: &[f64], b: &[f64], dofs: &[usize]) -> f64 {
    dofs.iter()
        .map(|&d| (a[d] - b[d]).abs())
        .fold(0.0, f64::max)
}

/// A planned motion of the runner (free speed, ready → 12 cm over the target of a tabletop
/// scene with distractors), then a straight 8 cm tool-axis descent (2 mm waypoints):
/// through the Controller against the simulator, every joint stays within 2 mrad of its
/// command, the goal is reached within 1 mrad, the move takes about the plan's time (the
/// targets are the plan's waypoints, passed at their via velocities), and the descent never
/// comes to rest between its waypoints.
#[test]
fn planned_motions_track_within_two_milliradians() {
    let suite = suite();
    let s = setup(&suite, "seen_2_4", "red_cube_into_blue_bin", 3);
    let panda = astra_robots::panda();
    let dofs = astra_control::trajectory::KinematicLimits::limited_dofs(&panda);
    let mut sim = sim_at(&s.scene, &s.start);
    let mut planner = planner(&s.scene);
    let start = JointState::at_rest(&s.start);
    let over = planner
        .plan_to_pose(&start, &over_target(&s.scene, &s.target, 0.12))
        .unwrap();
    let mut exec = Executor::new(&panda, planner.checker().clone(), options()).unwrap();
    exec.follow(&over).unwrap();
    let r = exec.run(&mut sim, 30.0, &mut |_| false).unwrap();
    eprintln!(
        "measured: the move tracks within {:.3} mrad, {:.3} s for a {:.3} s plan",
        r.max_tracking_error * 1e3,
        r.duration,
        over.trajectory.duration()
    );
    assert_eq!(r.end, MotionEnd::Reached);
    assert!(
        r.max_tracking_error < 2e-3,
        "tracking error {} rad",
        r.max_tracking_error
    );
    let goal = over.targets.last().unwrap();
    let here = sim.joint_positions();
    assert!(max_abs_diff(&here, &goal.q, &dofs) < 1e-3, "{here:?}");
    let planned = over.trajectory.duration();
    assert!(
        r.duration < 1.15 * planned + 0.15,
        "{} s against the plan's {planned} s",
        r.duration
    );

    let line = planner.cartesian(&here, 0.08).unwrap();
    assert!(line.targets.len() > 20, "{} targets", line.targets.len());
    let mut exec = Executor::new(&panda, planner.checker().clone(), options()).unwrap();
    exec.follow(&line).unwrap();
    let inner = (0.9 * line.trajectory.duration() / 0.001) as usize;
    let (r, slowest) = run_noting_slowest(&mut exec, &mut sim, 51..inner);
    eprintln!(
        "measured: the descent ({} targets) tracks within {:.3} mrad, {:.3} s for a {:.3} s \
         plan, never slower than {slowest:.3} rad/s between its ends",
        line.targets.len(),
        r.max_tracking_error * 1e3,
        r.duration,
        line.trajectory.duration()
    );
    assert_eq!(r.end, MotionEnd::Reached);
    assert!(r.max_tracking_error < 2e-3, "{}", r.max_tracking_error);
    assert!(
        slowest > 1e-2,
        "the arm stopped between waypoints ({slowest} rad/s)"
    );
    let goal = line.targets.last().unwrap();
    assert!(max_abs_diff(&sim.joint_positions(), &goal.q, &dofs) < 1e-3);
}

fn speed(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Runs the motion (30 s limit) and the slowest joint speed measured during `ticks` (counted
/// from 1).
fn run_noting_slowest(
    exec: &mut Executor,
    sim: &mut Sim,
    ticks: std::ops::Range<usize>,
) -> (astra_scenarios::executor::MotionReport, f64) {
    let mut slowest = f64::INFINITY;
    let mut tick = 0usize;
    let r = exec
        .run(sim, 30.0, &mut |sim| {
            tick += 1;
            if ticks.contains(&tick) {
                slowest = slowest.min(speed(&sim.joint_velocities()));
            }
            false
        })
        .unwrap();
    (r, slowest)
}

/// Mid-motion, a new plan from the moving state (the runner re-deciding): the arm goes on to
/// the new goal without coming to rest in between, and reaches it.
#[test]
fn a_goal_switched_mid_motion_is_reached_without_stopping() {
    let panda = astra_robots::panda();
    let dofs = astra_control::trajectory::KinematicLimits::limited_dofs(&panda);
    let scene = Scene::default();
    let ready = panda.configuration("ready").unwrap().to_vec();
    let mut sim = sim_at(&scene, &ready);
    let mut planner = planner(&scene);
    let mut a = ready.clone();
    a[0] += 0.8;
    a[3] += 0.3;
    let mut b = ready.clone();
    b[0] -= 0.4;
    b[1] += 0.2;
    let first = planner
        .plan_to_config(&JointState::at_rest(&ready), &a)
        .unwrap();
    let mut exec = Executor::new(&panda, planner.checker().clone(), options()).unwrap();
    exec.follow(&first).unwrap();
    // Half-way through the first motion.
    let half = first.trajectory.duration() / 2.0;
    let until = sim.time() + half;
    let r = exec.run(&mut sim, until, &mut |_| false).unwrap();
    assert_eq!(r.end, MotionEnd::TimedOut);
    let moving = JointState {
        q: sim.joint_positions(),
        qd: sim.joint_velocities(),
        qdd: exec.command().qdd.clone(),
    };
    assert!(speed(&moving.qd) > 0.1, "not moving at the switch");
    let second = planner.plan_to_config(&moving, &b).unwrap();
    exec.follow(&second).unwrap();
    let until = (0.8 * second.trajectory.duration() / 0.001) as usize;
    let (r, slowest) = run_noting_slowest(&mut exec, &mut sim, 1..until);
    eprintln!(
        "measured: after the switch at {:.2} rad/s the arm never went slower than \
         {slowest:.3} rad/s, tracking within {:.3} mrad",
        speed(&moving.qd),
        r.max_tracking_error * 1e3
    );
    assert_eq!(r.end, MotionEnd::Reached);
    assert!(
        slowest > 1e-2,
        "the arm came to rest after the switch ({slowest} rad/s)"
    );
    assert!(r.max_tracking_error < 2e-3, "{}", r.max_tracking_error);
    assert!(max_abs_diff(&sim.joint_positions(), &b, &dofs) < 1e-3);
}

/// A plan from `ready` turning the base by 1.2 rad in the empty scene, and that scene with a
/// `side`-metre box `name` where the hand passes half-way.
fn turn_with_box_halfway(name: &str, side: f64) -> (Planner, astra_control::planner::Plan, Scene) {
    let panda = astra_robots::panda();
    let ready = panda.configuration("ready").unwrap().to_vec();
    let mut planner = planner(&Scene::default());
    let mut goal = ready.clone();
    goal[0] += 1.2;
    let plan = planner
        .plan_to_config(&JointState::at_rest(&ready), &goal)
        .unwrap();
    let p = plan.trajectory.at(plan.trajectory.duration() * 0.5);
    let mut kin = astra_robots::KinematicsData::new(&panda);
    let hand = panda.link_id("panda_hand").unwrap();
    let c = astra_robots::frame_pose(&panda, &mut kin, &p.q, hand)
        .unwrap()
        .translation
        .vector;
    let scene = Scene::from_toml_str(
        &format!(
            "[[obstacle]]\nname = \"{name}\"\nshape = \"box\"\nsize = [{side}, {side}, {side}]\n\
             position = [{}, {}, {}]\n",
            c.x, c.y, c.z
        ),
        "box.toml",
        None,
    )
    .unwrap();
    (planner, plan, scene)
}

/// A box put into the path after the motion was planned (the executor's checker knows the
/// scene as it is now; the plan does not): the controller brakes to a safe stop, reported
/// with the colliding bodies, and the arm never touches the box (its distance to the box, in
/// the checker's model with the capsules inflated by 1 cm, stays positive at every measured
/// configuration).
#[test]
fn an_obstacle_put_into_the_path_after_planning_stops_the_arm_before_contact() {
    let panda = astra_robots::panda();
    let ready = panda.configuration("ready").unwrap().to_vec();
    // An 8 cm crate where the hand passes half-way.
    let (_, plan, blocked) = turn_with_box_halfway("crate", 0.08);
    let mut sim = sim_at(&blocked, &ready);
    let checker = CollisionChecker::new(&panda, &blocked);
    let mut exec = Executor::new(&panda, checker.clone(), options()).unwrap();
    exec.follow(&plan).unwrap();
    let mut data = checker.data();
    let mut closest = f64::INFINITY;
    let mut near = Vec::new();
    let r = exec
        .run(&mut sim, 30.0, &mut |sim| {
            checker
                .proximities(&mut data, &sim.joint_positions(), 0.05, &mut near)
                .unwrap();
            for p in near.iter().filter(|p| checker.body_name(p.b) == "crate") {
                closest = closest.min(p.distance);
            }
            false
        })
        .unwrap();
    eprintln!(
        "measured: {:?} after {:.3} s, the arm's closest approach to the crate {:.2} mm",
        r.end,
        r.duration,
        closest * 1e3
    );
    match &r.end {
        MotionEnd::Stopped(StopReason::Collision { a, b }) => {
            assert!(a == "crate" || b == "crate", "{a} against {b}");
        }
        other => panic!("ended {other:?}"),
    }
    assert!(closest > 0.0, "touched the crate ({closest} m)");
    let v = sim.joint_velocities();
    assert!(v.iter().all(|x| x.abs() < 1e-2), "not at rest: {v:?}");
}

/// An obstacle the executor does not know of (its checker is the empty scene the motion was
/// planned in) blocks the arm in the simulator: the controller re-plans from the measured
/// state the arm is pushed back to (at zero acceleration, so no limit check fires), and the
/// motion ends `Blocked` by the plan's duration plus the patience, with the arm braked to
/// rest; never a hang.
#[test]
fn an_arm_held_back_by_an_unknown_obstacle_ends_blocked() {
    let panda = astra_robots::panda();
    let ready = panda.configuration("ready").unwrap().to_vec();
    let (planner, plan, wall) = turn_with_box_halfway("wall", 0.3);
    let mut sim = sim_at(&wall, &ready);
    let options = options();
    let patience = options.patience_s;
    let mut exec = Executor::new(&panda, planner.checker().clone(), options).unwrap();
    exec.follow(&plan).unwrap();
    let r = exec.run(&mut sim, 30.0, &mut |_| false).unwrap();
    eprintln!(
        "measured: {:?} after {:.3} s of a {:.3} s plan, {} re-plans from the measured state",
        r.end,
        r.duration,
        plan.trajectory.duration(),
        exec.resyncs()
    );
    assert_eq!(r.end, MotionEnd::Blocked);
    assert!(
        r.duration < plan.trajectory.duration() + patience + 1.0,
        "{} s",
        r.duration
    );
    assert!(
        exec.resyncs() > 0,
        "the arm followed its command through a wall"
    );
    let v = speed(&sim.joint_velocities());
    assert!(v < 0.05, "not at rest: {v} rad/s");
}
