//! Grasps succeed or fail through contact and friction: a cube grasped from above is lifted,
//! the same grasp 3 cm to the side is not.

mod common;
use common::*;

use astra_control::PoseIk;
use astra_physics::{Sim, SimOptions};
use astra_scenarios::executor::MotionEnd;

/// What became of a grasp-and-lift.
struct Outcome {
    /// The cube's height after lifting (m).
    z: f64,
    /// The gripper's status after closing, on the table.
    grasped: bool,
    /// Whether the cube is held after lifting.
    held: bool,
}

/// Grasps at (`dx`, `dy`) from the cube's centre (the fingers close along y) and lifts by
/// 20 cm.
fn grasp_and_lift(dx: f64, dy: f64) -> Outcome {
    let panda = astra_robots::panda();
    let open = panda.configuration("ready_open").unwrap().to_vec();
    let mut sim = Sim::new(&panda, &cube_scene(), &open, &SimOptions::default()).unwrap();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").unwrap();
    let above = ik_at(&mut ik, &open, 0.5 + dx, dy, 0.15);
    let at = ik_at(&mut ik, &above, 0.5 + dx, dy, 0.025);
    let lifted = ik_at(&mut ik, &at, 0.5 + dx, dy, 0.225);
    go(&mut sim, 0.5, &above, 0.2);
    // Beside the cube a finger lands on its top: the arm is held back there.
    let end = go_watching(&mut sim, 0.5, &at, 0.3, &mut |_| {}).end;
    assert!(
        matches!(end, MotionEnd::Reached | MotionEnd::Blocked),
        "{end:?}"
    );
    sim.gripper_grasp(0.05, 0.05, 20.0, 0.005, 0.005).unwrap();
    for _ in 0..800 {
        sim.step().unwrap();
    }
    let grasped = sim.gripper_status().unwrap().is_grasped;
    // On the table it is grasped but not held: it still touches the table.
    assert!(!sim.object_held("cube"));
    go(&mut sim, 0.5, &lifted, 0.5);
    Outcome {
        z: sim.object_state("cube").unwrap().0.translation.vector.z,
        grasped,
        held: sim.object_held("cube"),
    }
}

#[test]
fn a_cube_grasped_from_above_is_lifted() {
    let o = grasp_and_lift(0.0, 0.0);
    assert!(o.grasped, "the grasp should register");
    assert!(o.held);
    assert!((o.z - 0.225).abs() < 0.01, "cube at z = {}", o.z);
}

/// 3 cm to the side along the closing axis, one finger comes down on the cube's top and the
/// hand cannot close around it: no grasp, nothing lifted.
#[test]
fn the_same_grasp_3cm_to_the_side_along_the_closing_axis_fails() {
    for dy in [0.03, -0.03] {
        let o = grasp_and_lift(0.0, dy);
        assert!(!o.grasped && !o.held, "dy = {dy}");
        assert!(o.z < 0.05, "dy = {dy}: cube at z = {}", o.z);
    }
}

/// Across the closing axis the pads (about 18 mm wide) clear the cube's edge beyond 3.4 cm: at
/// 4 cm nothing is grasped or lifted. (At 3 cm they still overlap the edge by 4 mm and, at
/// 20 N, lift the cube by it, as a real hand would.)
#[test]
fn the_same_grasp_4cm_to_the_side_across_the_closing_axis_misses() {
    let o = grasp_and_lift(0.04, 0.0);
    assert!(!o.grasped && !o.held);
    assert!(o.z < 0.05, "cube at z = {}", o.z);
}

/// Grasped, lifted 20 cm, then carried back and forth between y = ±0.2 m for 5 s with the TCP
/// reaching at least 0.5 m/s (at 40 % of the joint limits): the cube stays within 1.5 mm of
/// where it sat in the hand. The bound is what catches the regression the default options
/// fix: without friction in the stabilisation pass the same carry lets the cube creep out of
/// the fingers by more than that (measured values: `physics/tests/report.rs`).
#[test]
fn a_grasped_cube_is_carried_without_slipping() {
    const SLIP: f64 = 0.0015;
    let (fastest, worst, status) = carry(&SimOptions::default(), 0.4);
    assert!(fastest >= 0.5, "the TCP only reached {fastest} m/s");
    assert!(worst <= SLIP, "the cube slipped {worst} m in the hand");
    assert!(status.is_grasped, "{status:?}");
    let no_bias_friction = SimOptions {
        friction_in_bias_pass: false,
        ..SimOptions::default()
    };
    let (_, creep, _) = carry(&no_bias_friction, 0.4);
    assert!(
        creep > SLIP,
        "without friction in the bias pass the cube slipped only {creep} m: the bound guards nothing"
    );
}

/// Rapier's soft contacts scale with the bodies' masses: at 20 N its own stiffness lets the
/// 15 g fingers sink 4.8 mm each into a 50 g bar (the opening reads 30.4 mm on 40), and the bar
/// turns out of the hand as it is carried. The default options' finger contacts (4× stiffer)
/// keep the pads within 1.4 mm of its faces (37.2 mm; 8×: 38.6), and the bar stays in the hand.
/// (Grasped like the episode runner: closing at 0.1 m/s towards 0 with 20 N.)
#[test]
fn a_thin_light_bar_is_held_without_the_pads_sinking_into_it() {
    let (width, held) = grasp_bar(&SimOptions::default());
    assert!(
        width > 0.036,
        "the pads sank into the 40 mm bar: width {width}"
    );
    assert!(held, "the bar left the hand");
    let soft = SimOptions {
        finger_contact_stiffness: 1.0,
        ..SimOptions::default()
    };
    let (width, _) = grasp_bar(&soft);
    assert!(width < 0.033, "rapier's own stiffness: width {width}");
}
