//! Planning speed: direct tabletop motions and motions that must go around an obstacle.
//!
//! `cargo bench -p astra-control --bench planner`
//!
//! Direct: 64 random collision-free start/goal pairs over the tabletop scene whose straight
//! motion is free (fixed seed), each planned start-at-rest to goal (IK not included).
//! Around: `scenarios/scenes/wall.toml` and its two configurations, as `control/tests/planner.rs` (RRT-Connect, shortcutting,
//! time parameterisation and validation), with the sampling seed varied per iteration.

use std::hint::black_box;
use std::path::Path;

use astra_control::planner::{PlanKind, PlanOptions, Planner};
use astra_control::trajectory::JointState;
use astra_control::{CollisionChecker, Scene};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};

fn bench(c: &mut Criterion) {
    let panda = astra_robots::panda();
    let scene = Scene::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml"),
    )
    .expect("the example scene loads");
    let checker = CollisionChecker::new(&panda, &scene);
    let mut data = checker.data();
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut pairs = Vec::new();
    while pairs.len() < 64 {
        let mut draw = || -> Vec<f64> {
            let mut q: Vec<f64> = (0..panda.nq())
                .map(|i| rng.random_range(lo[i]..=hi[i]))
                .collect();
            q[7] = 0.0;
            q
        };
        let (a, b) = (draw(), draw());
        if !checker.in_collision(&mut data, &a).expect("valid")
            && checker
                .motion_is_valid(&mut data, &a, &b, 0.005)
                .expect("valid")
        {
            pairs.push((a, b));
        }
    }
    let mut planner = Planner::new(&panda, &scene, PlanOptions::default()).expect("planner");
    let mut i = 0;
    c.bench_function("plan_direct_tabletop", |bch| {
        bch.iter(|| {
            i = (i + 1) & 63;
            let (a, b) = &pairs[i];
            let plan = planner
                .plan_to_config(&JointState::at_rest(a), b)
                .expect("direct plan");
            debug_assert_eq!(plan.kind, PlanKind::Direct);
            black_box(plan.trajectory.duration())
        })
    });

    let wall = Scene::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/wall.toml"),
    )
    .expect("the wall scene loads");
    let ready = panda.configuration("ready").expect("ready").to_vec();
    let mut a = ready.clone();
    a[0] = 0.6;
    a[1] = 0.5;
    a[3] = -1.8;
    a[5] = 2.3;
    let mut b = a.clone();
    b[0] = -0.6;
    let mut seed = 0u64;
    c.bench_function("plan_around_wall_rrt_connect", |bch| {
        bch.iter(|| {
            seed += 1;
            let options = PlanOptions {
                random_seed: seed,
                ..PlanOptions::default()
            };
            let mut planner = Planner::new(&panda, &wall, options).expect("planner");
            let plan = planner
                .plan_to_config(&JointState::at_rest(&a), &b)
                .expect("a path exists");
            black_box(plan.trajectory.duration())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
