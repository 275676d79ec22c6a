//! Inverse dynamics, gravity torques and the mass matrix on the built-in Panda.
//!
//! `cargo bench -p astra-robots --bench dynamics`
//!
//! Each iteration uses the next of 1024 random in-limit states (fixed seed).

use std::hint::black_box;

use astra_robots::{DynamicsData, GRAVITY, gravity_torques, inverse_dynamics, mass_matrix};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};

type State = (Vec<f64>, Vec<f64>, Vec<f64>);

fn states(n: usize) -> Vec<State> {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let nq = panda.nq();
    (0..n)
        .map(|_| {
            let q = (0..nq).map(|i| rng.random_range(lo[i]..=hi[i])).collect();
            let qd = (0..nq).map(|_| rng.random_range(-1.5..=1.5)).collect();
            let qdd = (0..nq).map(|_| rng.random_range(-5.0..=5.0)).collect();
            (q, qd, qdd)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let panda = astra_robots::panda();
    let all = states(1024);
    let mut data = DynamicsData::new(&panda);
    let mut tau = vec![0.0; panda.nq()];
    let mut m = DMatrix::zeros(panda.nq(), panda.nq());

    let mut i = 0;
    c.bench_function("inverse_dynamics", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let (q, qd, qdd) = &all[i];
            inverse_dynamics(&panda, &mut data, q, qd, qdd, &GRAVITY, &mut tau).unwrap();
            black_box(&tau);
        })
    });
    c.bench_function("gravity_torques", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            gravity_torques(&panda, &mut data, black_box(&all[i].0), &GRAVITY, &mut tau).unwrap();
            black_box(&tau);
        })
    });
    c.bench_function("mass_matrix", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            mass_matrix(&panda, &mut data, black_box(&all[i].0), &mut m).unwrap();
            black_box(&m);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
