//! Helpers shared by the physics tests (each test binary uses a subset).
#![allow(dead_code)]

use std::path::Path;

use astra_control::trajectory::{JointState, TrajectoryGenerator};
use astra_control::{IkOptions, PoseIk, Scene};
use astra_physics::{GripperStatus, Sim, SimOptions};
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

// Grasps use libfranka's default epsilons (5 mm): rapier's soft contacts let the pads sink
// 1.5–2.3 mm each into a 0.1 kg cube at 20 N (the width reads 45.4–47 mm; report.rs).

/// Moves the arm along a straight jerk-limited joint motion to `goal`, commanding every step,
/// then holds for `hold` seconds.
pub fn go(sim: &mut Sim, generator: &mut TrajectoryGenerator, goal: &[f64], hold: f64) {
    let q = sim.joint_positions();
    let mut target = goal.to_vec();
    target[7] = q[7];
    let mut start = q.clone();
    start[7] = q[7];
    let traj = generator.line(&start, &target).unwrap();
    let steps = (traj.duration() / 0.001).ceil() as usize + (hold / 0.001) as usize;
    for k in 0..steps {
        let p = traj.at((k + 1) as f64 * 0.001);
        sim.command(&p.q, &p.qd).unwrap();
        sim.step().unwrap();
    }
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
    let mut generator = TrajectoryGenerator::new(&panda, scale).unwrap();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let above = ik_at(&mut ik, &open, 0.5, 0.0, 0.15);
    let at = ik_at(&mut ik, &above, 0.5, 0.0, 0.025);
    let lifted = ik_at(&mut ik, &at, 0.5, 0.0, 0.225);
    let left = ik_at(&mut ik, &lifted, 0.5, 0.2, 0.225);
    let right = ik_at(&mut ik, &lifted, 0.5, -0.2, 0.225);
    go(&mut sim, &mut generator, &above, 0.2);
    go(&mut sim, &mut generator, &at, 0.3);
    sim.gripper_grasp(0.05, 0.05, 20.0, 0.005, 0.005).unwrap();
    for _ in 0..800 {
        sim.step().unwrap();
    }
    go(&mut sim, &mut generator, &lifted, 0.3);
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
        let q = sim.joint_positions();
        let mut target = goal.clone();
        target[7] = q[7];
        let traj = generator.line(&q, &target).unwrap();
        let steps = (traj.duration() / 0.001).ceil() as usize;
        let mut last = sim.link_pose(tcp).unwrap().translation.vector;
        for s in 0..steps {
            let p = traj.at((s + 1) as f64 * 0.001);
            sim.command(&p.q, &p.qd).unwrap();
            sim.step().unwrap();
            let now = sim.link_pose(tcp).unwrap().translation.vector;
            fastest = fastest.max((now - last).norm() / 0.001);
            last = now;
            worst = worst.max((in_hand(&sim) - held).norm());
        }
    }
    (fastest, worst, sim.gripper_status().unwrap())
}

/// Tracks a jerk-limited motion from `ready` at `scale` of the limits, then 0.5 s of hold:
/// the largest joint tracking error, the final configuration and the goal.
pub fn track(options: &SimOptions, scale: f64) -> (f64, Vec<f64>, Vec<f64>) {
    let panda = astra_robots::panda();
    let mut generator = TrajectoryGenerator::new(&panda, scale).unwrap();
    let mut goal = ready();
    goal[0] = 0.6;
    goal[1] = -0.3;
    goal[3] = -2.0;
    let traj = generator
        .state_to_state(&JointState::at_rest(&ready()), &JointState::at_rest(&goal))
        .unwrap();
    let mut sim = Sim::new(&panda, &tabletop(), &ready(), options).unwrap();
    let mut worst: f64 = 0.0;
    let steps = (traj.duration() / 0.001).ceil() as usize + 500;
    for k in 0..steps {
        let p = traj.at((k + 1) as f64 * 0.001);
        sim.command_with_acceleration(&p.q, &p.qd, &p.qdd).unwrap();
        sim.step().unwrap();
        let q = sim.joint_positions();
        for (a, b) in q.iter().zip(&p.q).take(7) {
            worst = worst.max((a - b).abs());
        }
    }
    (worst, sim.joint_positions(), goal)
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
    let mut generator = TrajectoryGenerator::new(&panda, 0.4).unwrap();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let above = ik_at(&mut ik, &open, 0.5, 0.0, 0.15);
    let at = ik_at(&mut ik, &above, 0.5, 0.0, 0.01);
    let lifted = ik_at(&mut ik, &at, 0.5, 0.0, 0.21);
    let aside = ik_at(&mut ik, &lifted, 0.5, 0.2, 0.21);
    go(&mut sim, &mut generator, &above, 0.2);
    go(&mut sim, &mut generator, &at, 0.3);
    sim.gripper_grasp(0.0, 0.1, 20.0, 0.0, 0.08).unwrap();
    for _ in 0..800 {
        sim.step().unwrap();
    }
    let width = sim.gripper_status().unwrap().width;
    for goal in [&lifted, &aside, &lifted] {
        go(&mut sim, &mut generator, goal, 0.3);
    }
    (width, sim.object_held("bar"))
}
