//! Trajectory generation speed: ruckig plus the exact piecewise-cubic reconstruction.
//!
//! `cargo bench -p astra-control --bench trajectory`

use std::hint::black_box;

use astra_control::trajectory::{JointState, TrajectoryGenerator, TrajectoryPoint};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let panda = astra_robots::panda();
    let mut generator = TrajectoryGenerator::new(&panda, 1.0).expect("the Panda has jerk limits");
    let ready = panda.configuration("ready").expect("ready").to_vec();
    let start = JointState::at_rest(&ready);
    let mut goal = start.clone();
    goal.q[0] = 1.0;
    goal.q[1] = 0.3;
    goal.q[3] = -1.8;
    goal.q[5] = 2.2;
    let line = generator.state_to_state(&start, &goal).expect("feasible");
    println!(
        "rest-to-rest line: {:.3} s in {} pieces",
        line.duration(),
        line.pieces()
    );
    c.bench_function("trajectory_rest_to_rest_line", |b| {
        b.iter(|| {
            black_box(
                generator
                    .state_to_state(black_box(&start), &goal)
                    .expect("feasible"),
            )
        })
    });
    let mut moving = start.clone();
    moving.qd[0] = 1.0;
    moving.qd[1] = -0.5;
    moving.qdd[3] = 3.0;
    let curve = generator.state_to_state(&moving, &goal).expect("feasible");
    println!(
        "moving start: {:.3} s in {} pieces",
        curve.duration(),
        curve.pieces()
    );
    c.bench_function("trajectory_moving_start_to_rest", |b| {
        b.iter(|| {
            black_box(
                generator
                    .state_to_state(black_box(&moving), &goal)
                    .expect("feasible"),
            )
        })
    });
    let mut p = TrajectoryPoint::new(panda.nq());
    let mut t = 0.0;
    c.bench_function("trajectory_sample", |b| {
        b.iter(|| {
            t = (t + 0.0137) % curve.duration();
            curve.sample_into(black_box(t), &mut p);
            black_box(p.q[0])
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
