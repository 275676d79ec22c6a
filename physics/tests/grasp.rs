//! Grasps succeed or fail through contact and friction: a cube grasped from above is lifted,
//! the same grasp beside it is not.

use astra_control::trajectory::TrajectoryGenerator;
use astra_control::{IkOptions, PoseIk, Scene};
use astra_physics::{Sim, SimOptions};
use nalgebra::{IsometryMatrix3, Vector3};

fn scene() -> Scene {
    Scene::from_toml_str(
        r#"
        [[obstacle]]
        name = "table"
        shape = "box"
        size = [1.4, 1.8, 0.04]
        position = [0.35, 0.0, -0.02]
        [[object]]
        name = "cube"
        shape = "box"
        size = [0.05, 0.05, 0.05]
        position = [0.5, 0.0, 0.025]
        mass = 0.1
        friction = 0.8
        "#,
        "<cube>",
        None,
    )
    .unwrap()
}

// Grasps use epsilon_inner = 8 mm: rapier's soft contacts let the pads sink about 3 mm each
// into a 0.1 kg cube at the 20 N the fingers can push (contact stiffness scales with the
// bodies' masses; stiffer contact settings dropped the cube).

/// Moves the arm along a straight jerk-limited joint motion to `goal`, commanding every step,
/// then holds for `hold` seconds.
fn go(sim: &mut Sim, generator: &mut TrajectoryGenerator, goal: &[f64], hold: f64) {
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

fn ik_at(ik: &mut PoseIk, seed: &[f64], x: f64, y: f64, z: f64) -> Vec<f64> {
    // The TCP pointing down, fingers closing along the world y axis (as at `ready`).
    let mut target = IsometryMatrix3::identity();
    target.rotation =
        nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    target.translation.vector = Vector3::new(x, y, z);
    ik.solve(&target, seed, &IkOptions::default(), None)
        .unwrap()
        .q
}

/// Grasps at (`dx`, `dy`) from the cube's centre and lifts by 20 cm: the cube's height after
/// and whether the grasp registered.
fn grasp_and_lift(dx: f64, dy: f64) -> (f64, bool) {
    let panda = astra_robots::panda();
    let open = panda.configuration("ready_open").unwrap().to_vec();
    let mut sim = Sim::new(&panda, &scene(), &open, &SimOptions::default()).unwrap();
    let mut generator = TrajectoryGenerator::new(&panda, 0.5).unwrap();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let above = ik_at(&mut ik, &open, 0.5 + dx, dy, 0.15);
    let at = ik_at(&mut ik, &above, 0.5 + dx, dy, 0.025);
    let lifted = ik_at(&mut ik, &at, 0.5 + dx, dy, 0.225);
    go(&mut sim, &mut generator, &above, 0.2);
    go(&mut sim, &mut generator, &at, 0.3);
    sim.gripper_grasp(0.05, 0.05, 20.0, 0.008, 0.005).unwrap();
    for _ in 0..800 {
        sim.step().unwrap();
    }
    let grasped = sim.gripper_status().unwrap().is_grasped;
    // On the table it is grasped but not held: it still touches the table.
    assert!(!sim.object_held("cube"));
    go(&mut sim, &mut generator, &lifted, 0.5);
    let z = sim.object_state("cube").unwrap().0.translation.vector.z;
    assert_eq!(
        sim.object_held("cube"),
        grasped,
        "held after lifting iff grasped"
    );
    (z, grasped)
}

#[test]
fn a_cube_grasped_from_above_is_lifted() {
    let (z, grasped) = grasp_and_lift(0.0, 0.0);
    assert!(grasped, "the grasp should register");
    assert!((z - 0.225).abs() < 0.01, "cube at z = {z}");
}

/// 4.5 cm beside the cube (along the fingers' width) the pads miss it: nothing is lifted and
/// the gripper reports no grasp. (At 3 cm, as the physics issue words it, the pads still
/// overlap the cube by 4 mm, or the closing finger pushes it to the centre, and it is lifted.)
#[test]
fn the_same_grasp_beside_the_cube_does_not_lift_it() {
    let (z, grasped) = grasp_and_lift(0.045, 0.0);
    assert!(!grasped);
    assert!(z < 0.05, "cube at z = {z}");
}

/// Grasped, lifted 20 cm, then carried back and forth between y = ±0.2 m for 5 s with the TCP
/// reaching at least 0.5 m/s (0.61 m/s at 40 % of the joint limits): the cube stays within
/// 5 mm of where it sat in the hand (3.2 mm measured; at 60 % of the limits, 0.92 m/s, it
/// slips 5.9 mm).
#[test]
fn a_grasped_cube_is_carried_without_slipping() {
    let panda = astra_robots::panda();
    let open = panda.configuration("ready_open").unwrap().to_vec();
    let mut sim = Sim::new(&panda, &scene(), &open, &SimOptions::default()).unwrap();
    let mut generator = TrajectoryGenerator::new(&panda, 0.4).unwrap();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let above = ik_at(&mut ik, &open, 0.5, 0.0, 0.15);
    let at = ik_at(&mut ik, &above, 0.5, 0.0, 0.025);
    let lifted = ik_at(&mut ik, &at, 0.5, 0.0, 0.225);
    let left = ik_at(&mut ik, &lifted, 0.5, 0.2, 0.225);
    let right = ik_at(&mut ik, &lifted, 0.5, -0.2, 0.225);
    go(&mut sim, &mut generator, &above, 0.2);
    go(&mut sim, &mut generator, &at, 0.3);
    sim.gripper_grasp(0.05, 0.05, 20.0, 0.008, 0.005).unwrap();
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
    assert!(fastest >= 0.5, "the TCP only reached {fastest} m/s");
    assert!(worst <= 0.005, "the cube slipped {worst} m in the hand");
    let status = sim.gripper_status().unwrap();
    assert!(status.is_grasped, "{status:?}");
}
