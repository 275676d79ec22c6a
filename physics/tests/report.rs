//! The measurements behind the physics numbers in BENCHMARKS.md and the test comments:
//!
//! `cargo test --release -p astra-physics --test report -- --ignored --nocapture`

mod common;
use common::*;

use astra_physics::SimOptions;

#[test]
#[ignore = "a report, not a check: run with --ignored --nocapture"]
fn physics_report() {
    let full = SimOptions::default();
    let gravity_only = SimOptions {
        inertia_feedforward: false,
        ..SimOptions::default()
    };
    let pd_only = SimOptions {
        gravity_compensation: false,
        inertia_feedforward: false,
        ..SimOptions::default()
    };
    println!(
        "holding `ready` 5 s: worst deviation {:.3} mrad with gravity compensation, {:.3} mrad PD only",
        worst_deviation_holding(&full, 5.0) * 1e3,
        worst_deviation_holding(&pd_only, 5.0) * 1e3
    );
    for scale in [0.5, 1.0] {
        println!(
            "tracking at {scale} of the limits: {:.3} mrad with the full feed-forward, {:.3} mrad with gravity only",
            track(&full, scale).0 * 1e3,
            track(&gravity_only, scale).0 * 1e3
        );
    }
    let no_bias_friction = SimOptions {
        friction_in_bias_pass: false,
        ..SimOptions::default()
    };
    for (label, options, scale) in [
        ("defaults", &full, 0.4),
        ("defaults", &full, 0.6),
        ("no friction in the bias pass", &no_bias_friction, 0.4),
    ] {
        let (fastest, slip, status) = carry(options, scale);
        println!(
            "carry ({label}) at {scale} of the limits: TCP up to {fastest:.2} m/s, slip {:.2} mm, grasped at the end: {} (width {:.1} mm on the 50 mm cube)",
            slip * 1e3,
            status.is_grasped,
            status.width * 1e3
        );
    }
    for k in [1.0, 2.0, 4.0, 8.0] {
        let options = SimOptions {
            finger_contact_stiffness: k,
            ..SimOptions::default()
        };
        let (_, slip, status) = carry(&options, 0.4);
        let (width, held) = grasp_bar(&options);
        println!(
            "finger contacts {k}x rapier's: 40 mm, 50 g bar grasped at {:.1} mm, held after carrying: {held}; cube carry slip {:.2} mm, width {:.1} mm",
            width * 1e3,
            slip * 1e3,
            status.width * 1e3
        );
    }
}
