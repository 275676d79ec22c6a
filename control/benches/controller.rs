//! Control-tick speed: re-plan from the measured state, check the command (limits,
//! viability, collision at the command, clearance for braking) against the tabletop scene.
//!
//! `cargo bench -p astra-control --bench controller`

use std::hint::black_box;
use std::path::Path;

use astra_control::Scene;
use astra_control::controller::{Command, ControlStatus, Controller, ControllerOptions};
use astra_control::trajectory::JointState;
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let panda = astra_robots::panda();
    let scene = Scene::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml"),
    )
    .expect("the example scene loads");
    let mut ctl =
        Controller::new(&panda, &scene, ControllerOptions::default()).expect("controller");
    let ready = panda.configuration("ready").expect("ready").to_vec();
    let mut goals = [ready.clone(), ready.clone()];
    goals[0][0] = 1.2;
    goals[0][3] = -1.9;
    goals[1][0] = -1.2;
    goals[1][5] = 2.0;
    let mut state = JointState::at_rest(&ready);
    let mut cmd = Command::new(panda.nq());
    let mut which = 0;
    ctl.set_goal(&goals[0]).expect("free goal");
    c.bench_function("controller_tick_tracking_tabletop", |b| {
        b.iter(|| {
            ctl.tick(black_box(&state), &mut cmd).expect("valid state");
            if cmd.status != ControlStatus::Tracking {
                // Keep it moving: switch goals whenever one is reached (or a stop ends).
                which = 1 - which;
                ctl.set_goal(&goals[which]).expect("free goal");
            }
            state.q.clone_from(&cmd.q);
            state.qd.clone_from(&cmd.qd);
            state.qdd.clone_from(&cmd.qdd);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
