//! The simulated Panda: holds `ready` under gravity, tracks a planned motion, keeps resting
//! objects still, is deterministic, rejects bad inputs.

mod common;
use common::*;

use std::path::Path;

use astra_control::Scene;
use astra_physics::{Sim, SimError, SimOptions};

#[test]
fn holds_ready_under_gravity_within_a_milliradian() {
    let worst = worst_deviation_holding(&SimOptions::default(), 5.0);
    assert!(worst < 1e-3, "sagged {worst} rad");
    // The compensation is what holds it: PD alone sags by several milliradians.
    let pd_only = SimOptions {
        gravity_compensation: false,
        ..SimOptions::default()
    };
    let sag = worst_deviation_holding(&pd_only, 1.0);
    assert!(sag > 2e-3, "PD alone sagged only {sag} rad");
}

#[test]
fn the_start_is_where_kinematics_puts_it() {
    let panda = astra_robots::panda();
    let sim = Sim::new(&panda, &Scene::default(), &ready(), &SimOptions::default()).unwrap();
    let mut kin = astra_robots::KinematicsData::new(&panda);
    astra_robots::forward_kinematics(&panda, &mut kin, &ready()).unwrap();
    for link in 0..panda.links().len() {
        let l = astra_robots::LinkId(link);
        let sim_x = sim.link_pose(l).unwrap();
        let d = (sim_x.translation.vector - kin.pose(l).translation.vector).norm();
        assert!(d < 1e-5, "{}: {d} m", panda.link(l).name);
    }
    for (a, b) in sim.joint_positions().iter().zip(ready()) {
        assert!((a - b).abs() < 1e-5);
    }
}

#[test]
fn tracks_a_jerk_limited_motion() {
    // Gravity, inertial and velocity-product feed-forward, at the full joint limits.
    // Measured values with and without the feed-forward: `physics/tests/report.rs`.
    let (worst, q, goal) = track(&SimOptions::default(), 1.0);
    assert!(worst <= 2e-3, "tracking error {worst} rad");
    for d in 0..7 {
        assert!(
            (q[d] - goal[d]).abs() < 1e-3,
            "joint {d} settled at {}",
            q[d]
        );
    }
}

#[test]
fn resting_objects_stay_put() {
    let panda = astra_robots::panda();
    // Ten objects: primitives, a hull, a compound mug, a bowl and a plate.
    let scene = clutter();
    let mut sim = Sim::new(&panda, &scene, &ready(), &SimOptions::default()).unwrap();
    // Let contacts settle, then watch for 10 s.
    for _ in 0..500 {
        sim.step().unwrap();
    }
    let names: Vec<String> = sim.object_names().iter().map(|s| s.to_string()).collect();
    let start: Vec<_> = names
        .iter()
        .map(|n| sim.object_state(n).unwrap().0.translation.vector)
        .collect();
    for _ in 0..10_000 {
        sim.step().unwrap();
    }
    for (n, p0) in names.iter().zip(&start) {
        let p = sim.object_state(n).unwrap().0.translation.vector;
        assert!((p - p0).norm() < 1e-3, "{n} drifted {} m", (p - p0).norm());
    }
}

#[test]
fn same_inputs_give_bitwise_identical_states() {
    let panda = astra_robots::panda();
    let run = || {
        let mut sim = Sim::new(&panda, &tabletop(), &ready(), &SimOptions::default()).unwrap();
        let mut q = ready();
        for k in 0..1500 {
            q[0] = 0.5 * (k as f64 * 0.002).sin();
            sim.command(&q, &[0.0; 8]).unwrap();
            sim.step().unwrap();
        }
        let mut out: Vec<u64> = sim.joint_positions().iter().map(|v| v.to_bits()).collect();
        for n in sim.object_names() {
            let (x, v) = sim.object_state(n).unwrap();
            out.extend(x.translation.vector.iter().map(|c| c.to_bits()));
            out.extend(v.iter().map(|c| c.to_bits()));
        }
        out
    };
    assert_eq!(run(), run());
}

#[test]
fn bad_inputs_are_typed_errors() {
    let panda = astra_robots::panda();
    assert!(matches!(
        Sim::new(&panda, &Scene::default(), &[0.0; 3], &SimOptions::default()),
        Err(SimError::BadInput { .. })
    ));
    assert!(matches!(
        Sim::new(
            &panda,
            &Scene::default(),
            &ready(),
            &SimOptions {
                dt: 0.0,
                ..SimOptions::default()
            }
        ),
        Err(SimError::Options(_))
    ));
    for k in [0.5, f64::NAN, f64::INFINITY] {
        let r = Sim::new(
            &panda,
            &Scene::default(),
            &ready(),
            &SimOptions {
                finger_contact_stiffness: k,
                ..SimOptions::default()
            },
        );
        assert!(
            matches!(&r, Err(SimError::Options(m)) if m.contains("finger_contact_stiffness")),
            "{k}"
        );
    }
    let mut sim = Sim::new(&panda, &Scene::default(), &ready(), &SimOptions::default()).unwrap();
    let mut nan = ready();
    nan[2] = f64::NAN;
    assert!(matches!(
        sim.command(&nan, &[0.0; 8]),
        Err(SimError::BadInput { .. })
    ));
}

/// Objects dropped into the tabletop's bin from 30 cm land and stay inside its walls.
#[test]
fn objects_dropped_into_the_bin_stay_inside() {
    let panda = astra_robots::panda();
    let mut text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml"),
    )
    .unwrap();
    text.push_str(
        r#"
[[object]]
name = "dropped_cube"
shape = "box"
size = [0.05, 0.05, 0.05]
position = [0.42, -0.47, 0.3]
rpy = [0.3, 0.2, 0.1]
mass = 0.1
[[object]]
name = "dropped_ball"
shape = "sphere"
size = [0.03]
position = [0.5, -0.4, 0.35]
mass = 0.05
restitution = 0.3
"#,
    );
    let scene = Scene::from_toml_str(&text, "<bin drop>", None).unwrap();
    let mut sim = Sim::new(&panda, &scene, &ready(), &SimOptions::default()).unwrap();
    for _ in 0..3000 {
        sim.step().unwrap();
    }
    for name in ["dropped_cube", "dropped_ball"] {
        let (x, v) = sim.object_state(name).unwrap();
        let p = x.translation.vector;
        // Inside the walls (inner faces at x 0.30..0.60, y −0.59..−0.31) and on the floor.
        assert!(
            p.x > 0.30 && p.x < 0.60 && p.y > -0.59 && p.y < -0.31,
            "{name} at {p:?}"
        );
        assert!(p.z > 0.01 && p.z < 0.06, "{name} at height {}", p.z);
        assert!(v.norm() < 0.01, "{name} still moving at {v:?}");
    }
}

/// A ball dropped into the clutter scene's bowl and a cube onto its plate stay on them: the
/// containers' convex pieces hold what falls in.
#[test]
fn objects_dropped_into_a_bowl_and_onto_a_plate_stay_there() {
    let panda = astra_robots::panda();
    let mut text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/clutter.toml"),
    )
    .unwrap();
    text.push_str(
        r#"
[[object]]
name = "dropped_ball"
shape = "sphere"
size = [0.025]
position = [0.64, -0.14, 0.3]
mass = 0.05
restitution = 0.3
[[object]]
name = "dropped_cube"
shape = "box"
size = [0.04, 0.04, 0.04]
position = [0.47, 0.5, 0.25]
rpy = [0.2, 0.1, 0.0]
mass = 0.05
"#,
    );
    let scene = Scene::from_toml_str(&text, "<bowl drop>", None).unwrap();
    let mut sim = Sim::new(&panda, &scene, &ready(), &SimOptions::default()).unwrap();
    for _ in 0..3000 {
        sim.step().unwrap();
    }
    for (name, container, rim_radius, rim_height) in [
        ("dropped_ball", "pink_bowl", 0.08, 0.06),
        ("dropped_cube", "cyan_plate", 0.1, 0.02),
    ] {
        let (x, v) = sim.object_state(name).unwrap();
        let (c, _) = sim.object_state(container).unwrap();
        let p = c.inverse_transform_point(&nalgebra::Point3::from(x.translation.vector));
        assert!(
            p.x.hypot(p.y) < rim_radius && p.z > 0.0 && p.z < rim_height + 0.03,
            "{name} at {p:?} in {container}'s frame"
        );
        assert!(v.norm() < 0.01, "{name} still moving at {v:?}");
        // The container itself stayed upright on the table.
        assert!(c.rotation.angle() < 0.1, "{container} tipped");
    }
}

/// An object pushed off the table falls out of the world: it leaves the simulation (listed as
/// lost) instead of falling until it trips the divergence check.
#[test]
fn objects_falling_off_the_world_are_lost_not_diverged() {
    let panda = astra_robots::panda();
    let mut sim = Sim::new(&panda, &cube_scene(), &ready(), &SimOptions::default()).unwrap();
    sim.push_object("cube", nalgebra::Vector3::new(0.0, 0.5, 0.1))
        .unwrap();
    for _ in 0..15_000 {
        sim.step().unwrap();
    }
    assert_eq!(sim.lost_objects(), ["cube".to_string()]);
    let (x, _) = sim.object_state("cube").unwrap();
    assert!(x.translation.vector.z < -2.0 && x.translation.vector.z > -3.0);
}

#[test]
fn divergence_is_an_error_not_a_silent_state() {
    let panda = astra_robots::panda();
    let mut sim = Sim::new(&panda, &tabletop(), &ready(), &SimOptions::default()).unwrap();
    // A 0.1 kg cube hit with 10⁴ N·s leaves at 10⁵ m/s.
    sim.push_object("red_cube", nalgebra::Vector3::new(1.0e4, 0.0, 0.0))
        .unwrap();
    match sim.step() {
        Err(SimError::Diverged { what, .. }) => assert!(what.contains("red_cube"), "{what}"),
        other => panic!("expected divergence, got {other:?}"),
    }
    assert!(matches!(
        sim.push_object("no_such_object", nalgebra::Vector3::x()),
        Err(SimError::BadInput { .. })
    ));
}

/// The potential energy of the arm, `Σ m g z_com`.
fn potential(q: &[f64]) -> f64 {
    let panda = astra_robots::panda();
    let mut kin = astra_robots::KinematicsData::new(&panda);
    astra_robots::forward_kinematics(&panda, &mut kin, q).unwrap();
    panda
        .links()
        .iter()
        .enumerate()
        .filter_map(|(i, l)| l.inertial.map(|m| (i, m)))
        .map(|(i, m)| {
            let com = kin.pose(astra_robots::LinkId(i)) * m.origin;
            m.mass * 9.81 * com.translation.vector.z
        })
        .sum()
}

/// Holding still, each motor supplies the gravity torque `∂V/∂q` (checked against central
/// differences of the potential energy, an independent computation).
#[test]
fn holding_torques_match_gravity() {
    let panda = astra_robots::panda();
    let mut sim = Sim::new(&panda, &Scene::default(), &ready(), &SimOptions::default()).unwrap();
    for _ in 0..500 {
        sim.step().unwrap();
    }
    let tau = sim.joint_torques();
    let q = sim.joint_positions();
    for d in 0..7 {
        let h = 1e-6;
        let (mut qp, mut qm) = (q.clone(), q.clone());
        qp[d] += h;
        qm[d] -= h;
        let dv = (potential(&qp) - potential(&qm)) / (2.0 * h);
        assert!(
            (tau[d] - dv).abs() < 0.3,
            "joint {d}: motor {} vs dV/dq {dv}",
            tau[d]
        );
        assert!(tau[d].abs() <= panda.dof_limits(d).effort);
    }
}

/// `push_link`: a 40 N sideways push on the hand for 50 ms deflects the holding arm by
/// millimetres in the push's direction, the drives bring it back within a millimetre after a
/// second; bad pushes are refused.
#[test]
fn a_pushed_hand_deflects_and_returns() {
    let panda = astra_robots::panda();
    let hand = panda.link_id("panda_hand").unwrap();
    let mut sim = Sim::new(&panda, &Scene::default(), &ready(), &SimOptions::default()).unwrap();
    let q = ready();
    let zero = vec![0.0; q.len()];
    let start = sim.link_pose(hand).unwrap().translation.vector;
    sim.push_link(hand, nalgebra::Vector3::new(0.0, 40.0, 0.0), 0.05)
        .unwrap();
    let mut farthest = nalgebra::Vector3::zeros();
    for _ in 0..1000 {
        sim.command(&q, &zero).unwrap();
        sim.step().unwrap();
        let d = sim.link_pose(hand).unwrap().translation.vector - start;
        if d.norm() > farthest.norm() {
            farthest = d;
        }
    }
    assert!(farthest.norm() > 0.002, "deflected {farthest:?}");
    assert!(
        farthest.y > 0.8 * farthest.norm(),
        "along the push: {farthest:?}"
    );
    let back = (sim.link_pose(hand).unwrap().translation.vector - start).norm();
    assert!(back < 0.001, "{back} m off after 1 s");
    for (f, t) in [(f64::NAN, 0.05), (1.0, -1.0), (1.0, f64::INFINITY)] {
        let e = sim.push_link(hand, nalgebra::Vector3::new(f, 0.0, 0.0), t);
        assert!(
            matches!(e, Err(SimError::BadInput { .. })),
            "{f} N for {t} s: {e:?}"
        );
    }
    assert!(
        sim.push_link(astra_robots::LinkId(999), nalgebra::Vector3::x(), 0.1)
            .is_err()
    );
}

/// Rolling resistance (`SimOptions::rolling_resistance`): a ball pushed along the table comes
/// to rest about where `(5/7) g b / r` of deceleration puts it; without it, it rolls on.
#[test]
fn a_pushed_ball_stops_where_rolling_resistance_puts_it() {
    let panda = astra_robots::panda();
    let scene = Scene::from_toml_str(
        r#"
[[obstacle]]
name = "table"
shape = "box"
size = [1.4, 1.8, 0.04]
position = [0.35, 0.0, -0.02]
[[object]]
name = "ball"
shape = "sphere"
size = [0.035]
position = [0.3, 0.0, 0.035]
mass = 0.06
friction = 0.8
"#,
        "<ball>",
        None,
    )
    .unwrap();
    let run = |b: f64, seconds: f64| {
        let options = SimOptions {
            rolling_resistance: b,
            ..SimOptions::default()
        };
        let mut sim = Sim::new(&panda, &scene, &ready(), &options).unwrap();
        for _ in 0..200 {
            sim.step().unwrap();
        }
        let x0 = sim.object_state("ball").unwrap().0.translation.vector.x;
        // 0.2 m/s along x at the centre: it slides, then rolls at 5/7 of that.
        sim.push_object("ball", nalgebra::Vector3::new(0.06 * 0.2, 0.0, 0.0))
            .unwrap();
        for _ in 0..(seconds * 1000.0) as usize {
            sim.step().unwrap();
        }
        let (x, v) = sim.object_state("ball").unwrap();
        (x.translation.vector.x - x0, v.norm())
    };
    let b = SimOptions::default().rolling_resistance;
    assert!(b > 0.0);
    let (d, v) = run(b, 2.0);
    let v_roll = 5.0 / 7.0 * 0.2;
    let expected = v_roll * v_roll / (2.0 * 5.0 / 7.0 * 9.81 * b / 0.035);
    let (d0, v0) = run(0.0, 2.0);
    eprintln!("rolled {d} m (theory {expected} m), {v} m/s; without: {d0} m, {v0} m/s");
    assert!(v < 0.005, "still moving at {v} m/s after 2 s");
    assert!(
        (d - expected).abs() < 0.15 * expected,
        "rolled {d} m, rolling resistance gives {expected} m"
    );
    assert!(v0 > 0.1 && d0 > 0.25, "without it: {d0} m, still {v0} m/s");
    let bad = SimOptions {
        rolling_resistance: -1e-3,
        ..SimOptions::default()
    };
    let e = Sim::new(&panda, &scene, &ready(), &bad).unwrap_err();
    assert!(e.to_string().contains("rolling_resistance"), "{e}");
}

/// `SimOptions::robot_without_margin`: a tall box standing between the open fingers with its
/// top 7 cm below the hand's origin (between the lowest point of the Panda's hand capsule at
/// its own radius, 6.5 cm, and with the planning margin, 7.5 cm; Franka's hand mesh reaches
/// 6.6 cm) touches the hand only when the hand is simulated with the margin. (Without it the
/// gap is 5 mm: more than the 4 mm within which rapier keeps speculative contacts,
/// `SimOptions::prediction_distance`.)
#[test]
fn the_simulated_hand_has_no_planning_margin() {
    let panda = astra_robots::panda();
    let hand = panda.link_id("panda_hand").unwrap();
    let open = panda.configuration("ready_open").unwrap().to_vec();
    let mut kin = astra_robots::KinematicsData::new(&panda);
    astra_robots::forward_kinematics(&panda, &mut kin, &open).unwrap();
    let h = kin.pose(hand);
    // The hand points down at ready: its z axis is the world's -z.
    assert!(h.rotation.matrix().column(2).z < -0.999);
    let top = h.transform_point(&nalgebra::Point3::new(0.0, 0.0, 0.070));
    let scene = table_with_box("post", [0.03, 0.03, top.z], top.x, top.y, 0.5, 0.8);
    let touches = |without_margin: bool| {
        let options = SimOptions {
            robot_without_margin: without_margin,
            ..SimOptions::default()
        };
        let mut sim = Sim::new(&panda, &scene, &open, &options).unwrap();
        let zero = vec![0.0; open.len()];
        let mut touched = false;
        for _ in 0..50 {
            sim.command(&open, &zero).unwrap();
            sim.step().unwrap();
            touched |= sim.object_touches_link("post", hand);
        }
        touched
    };
    assert!(
        touches(false),
        "the hand with its margin did not touch the post"
    );
    assert!(
        !touches(true),
        "the hand without its margin touched the post"
    );
}
