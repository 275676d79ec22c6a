//! One physics step of the Panda (8 joints, URDF inertials, collision capsules and finger boxes)
//! with the tabletop scene (table, a five-wall bin, four objects).
//!
//! `cargo bench -p astra-physics --bench step`

use std::hint::black_box;
use std::path::Path;

use astra_control::Scene;
use astra_physics::{Camera, Sim, SimOptions};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let panda = astra_robots::panda();
    let scene = Scene::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes/tabletop.toml"),
    )
    .expect("the example scene loads");
    let ready = panda.configuration("ready").expect("ready").to_vec();
    let mut sim = Sim::new(&panda, &scene, &ready, &SimOptions::default()).expect("sim");
    // Let the objects settle first.
    for _ in 0..500 {
        sim.step().expect("stable");
    }
    c.bench_function("physics_step_1ms_panda_tabletop", |b| {
        b.iter(|| {
            sim.step().expect("stable");
            black_box(sim.time())
        })
    });
    let camera = Camera::tabletop(320, 240);
    c.bench_function("render_rgbd_320x240_tabletop", |b| {
        b.iter(|| black_box(sim.render(&camera).rgb.len()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
