//! FK and Jacobian speed on the built-in Panda.
//!
//! `cargo bench -p astra-robots --bench kinematics`
//!
//! Each iteration uses the next of 1024 random in-limit configurations (fixed seed), so branch
//! predictors and caches see realistic variety.

use std::hint::black_box;

use astra_robots::{JacobianFrame, KinematicsData, forward_kinematics, frame_jacobian, frame_pose};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Matrix6xX;
use rand::{Rng, SeedableRng};

fn configurations(n: usize) -> Vec<Vec<f64>> {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    (0..n)
        .map(|_| {
            (0..panda.nq())
                .map(|i| rng.random_range(lo[i]..=hi[i]))
                .collect()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let panda = astra_robots::panda();
    let tcp = panda.tcp().expect("the Panda has a TCP");
    let qs = configurations(1024);
    let mut data = KinematicsData::new(&panda);
    let mut jac = Matrix6xX::zeros(panda.nq());

    let mut i = 0;
    c.bench_function("fk_tcp", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(frame_pose(&panda, &mut data, black_box(&qs[i]), tcp).unwrap())
        })
    });
    c.bench_function("fk_all_frames", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            forward_kinematics(&panda, &mut data, black_box(&qs[i])).unwrap();
            black_box(data.pose(tcp));
        })
    });
    c.bench_function("fk_plus_tcp_jacobian", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let x = frame_jacobian(
                &panda,
                &mut data,
                black_box(&qs[i]),
                tcp,
                JacobianFrame::WorldAligned,
                &mut jac,
            )
            .unwrap();
            black_box((&x, &jac));
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
