//! Grasps succeed or fail through contact and friction: a cube grasped from above is lifted,
//! the same grasp beside it is not.

mod common;
use common::*;

use astra_control::PoseIk;
use astra_control::trajectory::TrajectoryGenerator;
use astra_physics::{Sim, SimOptions};

/// Grasps at (`dx`, `dy`) from the cube's centre and lifts by 20 cm: the cube's height after
/// and whether the grasp registered.
fn grasp_and_lift(dx: f64, dy: f64) -> (f64, bool) {
    let panda = astra_robots::panda();
    let open = panda.configuration("ready_open").unwrap().to_vec();
    let mut sim = Sim::new(&panda, &cube_scene(), &open, &SimOptions::default()).unwrap();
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
/// reaching at least 0.5 m/s (at 40 % of the joint limits): the cube stays within 5 mm of
/// where it sat in the hand. Measured values: `physics/tests/report.rs`.
#[test]
fn a_grasped_cube_is_carried_without_slipping() {
    let (fastest, worst, status) = carry(&SimOptions::default(), 0.4);
    assert!(fastest >= 0.5, "the TCP only reached {fastest} m/s");
    assert!(worst <= 0.005, "the cube slipped {worst} m in the hand");
    assert!(status.is_grasped, "{status:?}");
}
