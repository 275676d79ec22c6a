//! Pose-IK speed and success on random reachable TCP targets, and the dense kernels behind it.
//!
//! `cargo bench -p astra-control --bench ik`
//!
//! Before the criterion benchmarks it runs the evaluation twice: 10,000 targets = FK
//! of random in-limit configurations (seeds 2026 and 77), each solved from the `ready` pose to 1e-5 m
//! and 1e-4 rad, and prints the success rate and the median / p99 solve times.

use std::hint::black_box;
use std::time::Instant;

use astra_control::dense::{BoxQpWork, box_qp, cholesky_solve};
use astra_control::diffik::{
    AccelerationLimit, CollisionAvoidance, DiffIk, FrameTask, StepLimits, StepStatus,
};
use astra_control::{IkOptions, PoseIk};
use astra_robots::{KinematicsData, frame_pose};
use criterion::{Criterion, criterion_group, criterion_main};
use faer::linalg::solvers::Solve;
use nalgebra::{DMatrix, DVector, IsometryMatrix3};
use rand::{Rng, SeedableRng};

fn targets(count: usize, seed: u64) -> Vec<IsometryMatrix3<f64>> {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut kin = KinematicsData::new(&panda);
    let tcp = panda.tcp().expect("the Panda has a TCP");
    (0..count)
        .map(|_| {
            let q: Vec<f64> = (0..panda.nq())
                .map(|i| rng.random_range(lo[i]..=hi[i]))
                .collect();
            frame_pose(&panda, &mut kin, &q, tcp).expect("valid configuration")
        })
        .collect()
}

fn evaluation(target_seed: u64) {
    let panda = astra_robots::panda();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").expect("the TCP frame exists");
    let seed = panda.configuration("ready").expect("ready").to_vec();
    let options = IkOptions::default();
    let goals = targets(10_000, target_seed);
    let mut times = Vec::with_capacity(goals.len());
    let mut ok = 0usize;
    let mut attempts = 0usize;
    for t in &goals {
        let start = Instant::now();
        let r = ik.solve(t, &seed, &options, None);
        times.push(start.elapsed().as_secs_f64());
        if let Ok(s) = r {
            ok += 1;
            attempts += s.attempts;
        }
    }
    times.sort_by(f64::total_cmp);
    let pct = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize] * 1e3;
    println!(
        "pose IK on 10,000 random reachable TCP targets (seed {target_seed}) from `ready`: success {:.2}% ({ok}), median {:.4} ms, p99 {:.3} ms, max {:.3} ms, mean attempts {:.2}",
        100.0 * ok as f64 / goals.len() as f64,
        pct(0.5),
        pct(0.99),
        pct(1.0),
        attempts as f64 / ok.max(1) as f64,
    );
}

fn bench(c: &mut Criterion) {
    // The target set, and a second one to check the result is not tuned to it.
    evaluation(2026);
    evaluation(77);
    let panda = astra_robots::panda();
    let mut ik = PoseIk::new(&panda, "panda_hand_tcp").expect("the TCP frame exists");
    let seed = panda.configuration("ready").expect("ready").to_vec();
    let options = IkOptions::default();
    let goals = targets(1024, 7);
    let mut i = 0;
    c.bench_function("pose_ik_random_target_from_ready", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(
                ik.solve(black_box(&goals[i]), &seed, &options, None)
                    .is_ok(),
            )
        })
    });

    // One differential-IK QP step (clarabel), without and with collision rows (tabletop).
    let scene = astra_control::Scene::from_file(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml"),
    )
    .expect("the example scene loads");
    let checker = astra_control::CollisionChecker::new(&panda, &scene);
    let mut cdata = checker.data();
    let mut dik = DiffIk::for_frame(&panda, "panda_hand_tcp").expect("the TCP frame exists");
    // Low over the table so that the hand, fingers and wrist are within the influence distance.
    let mut low = seed.clone();
    low[1] = 0.6;
    low[3] = -1.75;
    low[5] = 2.3;
    let mut target = astra_robots::frame_pose(
        &panda,
        &mut KinematicsData::new(&panda),
        &low,
        panda.tcp().expect("tcp"),
    )
    .expect("valid");
    target.translation.vector.z -= 0.05;
    let task = FrameTask {
        frame: panda.tcp().expect("tcp"),
        target,
        weights: [1.0; 6],
        gain: 0.5,
    };
    let mut dq = vec![0.0; panda.nq()];
    let plain = StepLimits {
        acceleration: Some(AccelerationLimit {
            previous_velocity: vec![0.0; panda.nq()],
            scale: 1.0,
        }),
        ..StepLimits::default()
    };
    c.bench_function("diffik_qp_step_limits_only", |b| {
        b.iter(|| {
            black_box(
                dik.step(
                    &low,
                    0.001,
                    std::slice::from_ref(&task),
                    None,
                    1e-6,
                    &plain,
                    None,
                    &mut dq,
                )
                .expect("valid"),
            )
        })
    });
    let with_collision = StepLimits {
        collision: Some(CollisionAvoidance {
            safety_distance: 0.005,
            influence_distance: 0.1,
            gain: 0.5,
        }),
        ..plain.clone()
    };
    let mut rows = 0;
    c.bench_function("diffik_qp_step_with_collision_rows", |b| {
        b.iter(|| {
            let s = dik
                .step(
                    &low,
                    0.001,
                    std::slice::from_ref(&task),
                    None,
                    1e-6,
                    &with_collision,
                    Some((&checker, &mut cdata)),
                    &mut dq,
                )
                .expect("valid");
            if let StepStatus::Solved { collision_rows, .. } = s {
                rows = collision_rows;
            }
            black_box(s)
        })
    });
    println!("collision rows in the QP: {rows}");

    // The 7 × 7 normal equations of one LM step: hand-written Cholesky vs nalgebra vs faer.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let a = DMatrix::from_fn(6, 7, |_, _| rng.random_range(-1.0..1.0));
    let h = a.transpose() * &a + DMatrix::identity(7, 7) * 1e-3;
    let g = DVector::from_fn(7, |_, _| rng.random_range(-1.0..1.0));
    let hrow: Vec<f64> = h.transpose().iter().copied().collect();
    let mut buf = hrow.clone();
    let mut x = vec![0.0; 7];
    c.bench_function("dense_7x7_cholesky_solve_handwritten", |b| {
        b.iter(|| {
            buf.copy_from_slice(&hrow);
            black_box(cholesky_solve(&mut buf, 7, black_box(g.as_slice()), &mut x))
        })
    });
    let hs = nalgebra::SMatrix::<f64, 7, 7>::from_iterator(h.iter().copied());
    let gs = nalgebra::SVector::<f64, 7>::from_iterator(g.iter().copied());
    c.bench_function("dense_7x7_cholesky_solve_nalgebra_static", |b| {
        b.iter(|| black_box(black_box(hs).cholesky().map(|c| c.solve(&gs))))
    });
    c.bench_function("dense_7x7_cholesky_solve_nalgebra_dynamic", |b| {
        b.iter(|| black_box(black_box(h.clone()).cholesky().map(|c| c.solve(&g))))
    });
    let hf = faer::Mat::<f64>::from_fn(7, 7, |i, j| h[(i, j)]);
    let gf = faer::Mat::<f64>::from_fn(7, 1, |i, _| g[i]);
    c.bench_function("dense_7x7_cholesky_solve_faer", |b| {
        b.iter(|| {
            let llt = black_box(&hf)
                .llt(faer::Side::Lower)
                .expect("positive definite");
            black_box(llt.solve(&gf))
        })
    });
    let lo = vec![-0.05; 7];
    let hi = vec![0.05; 7];
    let mut work = BoxQpWork::new(7);
    c.bench_function("dense_7x7_box_qp_active_set", |b| {
        b.iter(|| {
            black_box(box_qp(
                &hrow,
                black_box(g.as_slice()),
                &lo,
                &hi,
                &mut work,
                &mut x,
            ))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
