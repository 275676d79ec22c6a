//! One physics step of the Panda (8 joints, URDF inertials, collision capsules and finger boxes)
//! with the cluttered tabletop (`scenarios/scenes/clutter.toml`: table, a bin, ten objects
//! including a compound mug, a hull, a bowl and a plate), as the physics issue specifies; and
//! the four-object tabletop for comparison.
//!
//! `cargo bench -p astra-physics --bench step`

use std::hint::black_box;
use std::path::Path;

use astra_control::Scene;
use astra_physics::{Camera, Sim, SimOptions};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let panda = astra_robots::panda();
    let ready = panda.configuration("ready").expect("ready").to_vec();
    let load = |name: &str, options: &SimOptions| {
        let scene = Scene::from_file(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../scenarios/scenes")
                .join(name),
        )
        .expect("the example scene loads");
        let mut sim = Sim::new(&panda, &scene, &ready, options).expect("sim");
        // Let the objects settle first.
        for _ in 0..500 {
            sim.step().expect("stable");
        }
        sim
    };
    let mut small = load("tabletop.toml", &SimOptions::default());
    c.bench_function("physics_step_1ms_panda_tabletop", |b| {
        b.iter(|| {
            small.step().expect("stable");
            black_box(small.time())
        })
    });
    let mut awake = load(
        "clutter.toml",
        &SimOptions {
            objects_can_sleep: false,
            ..SimOptions::default()
        },
    );
    c.bench_function("physics_step_1ms_panda_clutter_10_objects_awake", |b| {
        b.iter(|| {
            awake.step().expect("stable");
            black_box(awake.time())
        })
    });
    let mut wide = load(
        "clutter.toml",
        &SimOptions {
            objects_can_sleep: false,
            prediction_distance: 0.02,
            ..SimOptions::default()
        },
    );
    c.bench_function(
        "physics_step_1ms_panda_clutter_10_objects_awake_2cm_prediction",
        |b| {
            b.iter(|| {
                wide.step().expect("stable");
                black_box(wide.time())
            })
        },
    );
    let mut sim = load("clutter.toml", &SimOptions::default());
    c.bench_function("physics_step_1ms_panda_clutter_10_objects", |b| {
        b.iter(|| {
            sim.step().expect("stable");
            black_box(sim.time())
        })
    });
    let camera = Camera::tabletop(320, 240);
    c.bench_function("render_rgbd_320x240_clutter", |b| {
        b.iter(|| black_box(sim.render(&camera).rgb.len()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
