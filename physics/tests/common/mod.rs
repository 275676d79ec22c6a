//! Helpers shared by the physics tests (each test binary uses a subset).
#![allow(dead_code)]

use std::path::Path;

use astra_control::trajectory::{JointState, TrajectoryGenerator};
use astra_control::{CollisionChecker, IkOptions, PoseIk, Scene};
use astra_physics::{GripperStatus, Sim, SimOptions};
use astra_scenarios::executor::{Executor, ExecutorOptions, MotionEnd, MotionReport};
use nalgebra::{IsometryMatrix3, Vector3};

/// The example tabletop scene.
pub fn tabletop() -> Scene {
    Scene::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml"),
    )
    .unwrap()
}

/// The cluttered tabletop: a bin and ten objects of every shape kind (compounds, a hull, a
/// bowl, a plate).
pub fn clutter() -> Scene {
    Scene::from_file(Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/clutter.toml"))
        .unwrap()
}

/// The Panda's `ready` configuration.
pub fn ready() -> Vec<f64> {
    astra_robots::panda()
        .configuration("ready")
        .unwrap()
        .to_vec()
}

/// A table (top at z = 0) with one box object `name` of `size` (m) resting centred at
/// (`x`, `y`), its `mass` (kg) and `friction`.
pub fn table_with_box(
    name: &str,
    size: [f64; 3],
    x: f64,
    y: f64,
    mass: f64,
    friction: f64,
) -> Scene {
    let text = format!(
        r#"
        [[obstacle]]
        name = "table"
        shape = "box"
        size = [1.4, 1.8, 0.04]
        position = [0.35, 0.0, -0.02]
        [[object]]
        name = "{name}"
        shape = "box"
        size = [{}, {}, {}]
        position = [{x}, {y}, {}]
        mass = {mass}
        friction = {friction}
        "#,
        size[0],
        size[1],
        size[2],
        size[2] / 2.0
    );
    Scene::from_toml_str(&text, name, None).unwrap()
}

/// A table with a 5 cm, 0.1 kg cube at (0.5, 0, 0.025).
pub fn cube_scene() -> Scene {
    table_with_box("cube", [0.05, 0.05, 0.05], 0.5, 0.0, 0.1, 0.8)
}

// Grasps use libfranka's default epsilons (5 mm): rapier's own soft contacts let the pads sink
// up to 2.45 mm each into a 0.1 kg cube at 20 N (the width reads 45.1 mm; report.rs), the
// default options' stiffer finger contacts 0.6 mm.

/// Moves the arm to `goal` (the fingers stay as they are) through the executor, the 1 kHz
/// Controller against `sim`, as an episode's motions run, at `scale` of the joint limits, then
/// holds the goal for `hold` s; calls `watch` after every step. The Controller checks the
/// limits and the robot against itself, not the scene: contact with the table and the objects
/// is what these tests measure. Returns the motion's report (it may end `Blocked`: a finger
/// pressed onto an object).
pub fn go_watching(
    sim: &mut Sim,
    scale: f64,
    goal: &[f64],
    hold: f64,
    watch: &mut dyn FnMut(&mut Sim),
) -> MotionReport {
    let panda = astra_robots::panda();
    let q = sim.joint_positions();
    let mut target = goal.to_vec();
    target[7] = q[7];
    // The plan's time, for the executor's patience: a straight jerk-limited motion.
    let expected = TrajectoryGenerator::new(&panda, scale)
        .unwrap()
        .line(&q, &target)
        .unwrap()
        .duration();
    let options = ExecutorOptions {
        limit_scale: scale,
        settle_s: hold,
        ..ExecutorOptions::default()
    };
    let checker = CollisionChecker::new(&panda, &Scene::default());
    let mut exec = Executor::new(&panda, checker, options).unwrap();
    exec.follow_targets(&[JointState::at_rest(&target)], expected)
        .unwrap();
    exec.run(sim, f64::INFINITY, &mut |sim: &mut Sim| {
        watch(sim);
        false
    })
    .unwrap()
}

/// [`go_watching`] without a watcher, for a motion that must reach its goal.
pub fn go(sim: &mut Sim, scale: f64, goal: &[f64], hold: f64) -> MotionReport {
    let report = go_watching(sim, scale, goal, hold, &mut |_| {});
    assert_eq!(report.end, MotionEnd::Reached, "{report:?}");
    report
}

/// An IK solution with the TCP at (x, y, z) pointing down.
pub fn ik_at(ik: &mut PoseIk, seed: &[f64], x: f64, y: f64, z: f64) -> Vec<f64> {
    // The TCP pointing down, fingers closing along the world y axis (as at `ready`).
    let mut target = IsometryMatrix3::identity();
    target.rotation =
        nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    target.translation.vector = Vector3::new(x, y, z);
    ik.solve(&target, seed, &IkOptions::default(), None)
        .unwrap()
        .q
}

/// Grasps the cube from above, lifts it 20 cm and carries it back and forth between
/// y = ±0.2 m for 5 s, moving at `scale` of the joint limits: the TCP's top speed (m/s), the
/// cube's largest displacement in the hand (m) and the gripper status at the end.
pub fn carry(options: &SimOptions, scale: f64) -> (f64, f64, GripperStatus) {
    let panda = astra_robots::panda();
    let open = panda.configuration("ready_open").unwrap().to_vec();
    let mut sim = Sim::new(&panda, &cube_scene(), &open, options).unwrap();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let above = ik_at(&mut ik, &open, 0.5, 0.0, 0.15);
    let at = ik_at(&mut ik, &above, 0.5, 0.0, 0.025);
    let lifted = ik_at(&mut ik, &at, 0.5, 0.0, 0.225);
    let left = ik_at(&mut ik, &lifted, 0.5, 0.2, 0.225);
    let right = ik_at(&mut ik, &lifted, 0.5, -0.2, 0.225);
    go(&mut sim, scale, &above, 0.2);
    go(&mut sim, scale, &at, 0.3);
    sim.gripper_grasp(0.05, 0.05, 20.0, 0.005, 0.005).unwrap();
    for _ in 0..800 {
        sim.step().unwrap();
    }
    go(&mut sim, scale, &lifted, 0.3);
    let tcp = panda.tcp().unwrap();
    let in_hand = |sim: &Sim| {
        let x = sim.link_pose(tcp).unwrap();
        let p = sim.object_state("cube").unwrap().0.translation.vector;
        x.inverse_transform_point(&nalgebra::Point3::from(p)).coords
    };
    let held = in_hand(&sim);
    let start = sim.time();
    let mut worst: f64 = 0.0;
    let mut fastest: f64 = 0.0;
    let mut k = 0;
    while sim.time() - start < 5.0 {
        let goal = if k % 2 == 0 { &left } else { &right };
        k += 1;
        let mut last = sim.link_pose(tcp).unwrap().translation.vector;
        let report = go_watching(&mut sim, scale, goal, 0.0, &mut |sim: &mut Sim| {
            let now = sim.link_pose(tcp).unwrap().translation.vector;
            fastest = fastest.max((now - last).norm() / 0.001);
            last = now;
            worst = worst.max((in_hand(sim) - held).norm());
        });
        assert_eq!(report.end, MotionEnd::Reached, "{report:?}");
    }
    (fastest, worst, sim.gripper_status().unwrap())
}

/// Tracks a jerk-limited motion from `ready` at `scale` of the limits through the executor,
/// then 0.5 s of hold: the largest joint tracking error (the measured position after each step
/// against that step's command), the final configuration and the goal.
pub fn track(options: &SimOptions, scale: f64) -> (f64, Vec<f64>, Vec<f64>) {
    let panda = astra_robots::panda();
    let mut goal = ready();
    goal[0] = 0.6;
    goal[1] = -0.3;
    goal[3] = -2.0;
    let mut sim = Sim::new(&panda, &tabletop(), &ready(), options).unwrap();
    let report = go(&mut sim, scale, &goal, 0.5);
    (report.max_tracking_error, sim.joint_positions(), goal)
}

/// The largest deviation from `ready` while holding it for `seconds`.
pub fn worst_deviation_holding(options: &SimOptions, seconds: f64) -> f64 {
    let panda = astra_robots::panda();
    let mut sim = Sim::new(&panda, &tabletop(), &ready(), options).unwrap();
    let mut worst: f64 = 0.0;
    let steps = (seconds / options.dt).round() as usize;
    for _ in 0..steps {
        sim.step().unwrap();
        let q = sim.joint_positions();
        for (d, r) in ready().iter().enumerate().take(7) {
            worst = worst.max((q[d] - r).abs());
        }
    }
    worst
}

/// A table with a spatula-like bar (22 × 4 × 1 cm, 50 g) lying along x at (0.5, 0).
pub fn bar_scene() -> Scene {
    table_with_box("bar", [0.22, 0.04, 0.01], 0.5, 0.0, 0.05, 0.9)
}

/// Grasps the bar across its 4 cm at 20 N (the pads' centre 1 cm over the table, as the
/// expert does), lifts it 20 cm and carries it to y = 0.2 m and back: the opening after
/// closing and whether the bar is still held at the end.
pub fn grasp_bar(options: &SimOptions) -> (f64, bool) {
    let panda = astra_robots::panda();
    let open = panda.configuration("ready_open").unwrap().to_vec();
    let mut sim = Sim::new(&panda, &bar_scene(), &open, options).unwrap();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let above = ik_at(&mut ik, &open, 0.5, 0.0, 0.15);
    let at = ik_at(&mut ik, &above, 0.5, 0.0, 0.01);
    let lifted = ik_at(&mut ik, &at, 0.5, 0.0, 0.21);
    let aside = ik_at(&mut ik, &lifted, 0.5, 0.2, 0.21);
    go(&mut sim, 0.4, &above, 0.2);
    go(&mut sim, 0.4, &at, 0.3);
    sim.gripper_grasp(0.0, 0.1, 20.0, 0.0, 0.08).unwrap();
    for _ in 0..800 {
        sim.step().unwrap();
    }
    let width = sim.gripper_status().unwrap().width;
    for goal in [&lifted, &aside, &lifted] {
        go(&mut sim, 0.4, goal, 0.3);
    }
    (width, sim.object_held("bar"))
}
