//! Collision-checking speed: the Panda (self) against the tabletop scene's 10 bodies.
//!
//! `cargo bench -p astra-control --bench collision`
//!
//! Configurations are random, in limits and collision-free (fixed seed), so no query stops
//! early at a first hit: the worst case of a planner's validity check. The same for the mesh
//! model (`astra_robots::panda_meshes`: the hulls of Franka's collision meshes, through
//! parry's GJK where their enclosing capsules meet), names ending `_meshes`.

use std::hint::black_box;
use std::path::Path;

use astra_control::{CollisionChecker, Scene};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};

fn bench(c: &mut Criterion) {
    bench_model(c, &astra_robots::panda(), "");
    bench_model(c, &astra_robots::panda_meshes(), "_meshes");
}

fn bench_model(c: &mut Criterion, panda: &astra_robots::RobotModel, suffix: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml");
    let scene = Scene::from_file(path).expect("the example scene loads");
    let checker = CollisionChecker::new(panda, &scene);
    let mut data = checker.data();
    let (lo, hi) = panda.position_limits();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut free = Vec::new();
    while free.len() < 256 {
        let q: Vec<f64> = (0..panda.nq())
            .map(|i| rng.random_range(lo[i]..=hi[i]))
            .collect();
        if !checker
            .in_collision(&mut data, &q)
            .expect("valid configuration")
        {
            free.push(q);
        }
    }
    let mut i = 0;
    c.bench_function(&format!("in_collision_self_plus_10_bodies{suffix}"), |b| {
        b.iter(|| {
            i = (i + 1) & 255;
            black_box(
                checker
                    .in_collision(&mut data, black_box(&free[i]))
                    .expect("valid"),
            )
        })
    });
    let mut out = Vec::with_capacity(64);
    c.bench_function(
        &format!("proximities_5cm_self_plus_10_bodies{suffix}"),
        |b| {
            b.iter(|| {
                i = (i + 1) & 255;
                checker
                    .proximities(&mut data, black_box(&free[i]), 0.05, &mut out)
                    .expect("valid");
                black_box(out.len())
            })
        },
    );
    let ready = panda.configuration("ready").expect("ready").to_vec();
    let mut far = ready.clone();
    far[0] = 1.0;
    far[3] = -1.8;
    c.bench_function(&format!("motion_check_ready_to_far_5mm{suffix}"), |b| {
        b.iter(|| {
            black_box(
                checker
                    .motion_is_valid(&mut data, &ready, &far, 0.005)
                    .expect("valid"),
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
