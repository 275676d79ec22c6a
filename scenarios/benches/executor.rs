//! The executor's tick inside an episode: an evaluation episode's scene (seen_6_8: the
//! container and 8 distractors on the table), a motion the runner plans through it, and every
//! 1 ms tick of [`Executor::tick`] (measure the simulator, re-plan with ruckig from the
//! measured state, check limits, viability and collisions with look-ahead, command, and one
//! simulator step), against the simulator step alone in the same scene. The collision checks
//! cover every body of the scene (the runner's own checker leaves the movable objects out, so
//! this bounds its tick from above).
//!
//! `cargo bench -p astra-scenarios --bench executor`

use std::hint::black_box;

use astra_control::controller::ControlStatus;
use astra_control::planner::{PlanOptions, Planner};
use astra_control::trajectory::JointState;
use astra_physics::{Sim, SimOptions};
use astra_scenarios::Suite;
use astra_scenarios::episode::FREE_SPEED;
use astra_scenarios::executor::{Executor, ExecutorOptions};
use astra_scenarios::sample::{Placement, draw};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{IsometryMatrix3, Translation3, Vector3};

fn bench(c: &mut Criterion) {
    let suite = Suite::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/suites/eval.toml"))
        .expect("the evaluation suite loads");
    let split = suite.split("seen_6_8").expect("split");
    let task = suite.task("red_cube_into_blue_bin").expect("task");
    let s = draw(&suite, split, task, 3, &Placement::default()).expect("an episode");
    assert!(s.scene.objects.len() >= 7, "the target and 6-8 distractors");
    let panda = astra_robots::panda();
    let options = PlanOptions {
        limit_scale: FREE_SPEED,
        ..PlanOptions::default()
    };
    let mut planner = Planner::new(&panda, &s.scene, options).expect("planner");
    let p = s
        .scene
        .body(&s.target)
        .expect("target")
        .pose
        .translation
        .vector;
    let over = IsometryMatrix3::from_parts(
        Translation3::from(Vector3::new(p.x, p.y, p.z + 0.12)),
        nalgebra::Rotation3::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
    );
    let there = planner
        .plan_to_pose(&JointState::at_rest(&s.start), &over)
        .expect("a motion over the target");
    let goal = there.targets.last().expect("a goal").q.clone();
    let back = planner
        .plan_to_config(&JointState::at_rest(&goal), &s.start)
        .expect("a motion back");
    let plans = [there, back];
    let mut sim = Sim::new(&panda, &s.scene, &s.start, &SimOptions::default()).expect("sim");
    let mut exec = Executor::new(
        &panda,
        planner.checker().clone(),
        ExecutorOptions {
            limit_scale: FREE_SPEED,
            ..ExecutorOptions::default()
        },
    )
    .expect("executor");
    let mut which = 0;
    exec.follow(&plans[which]).expect("follow");
    c.bench_function("executor_tick_in_episode_seen_6_8", |b| {
        b.iter(|| {
            black_box(exec.tick(&mut sim).expect("a tick"));
            if matches!(exec.status(), ControlStatus::Reached | ControlStatus::Idle) {
                // Keep it moving: there and back.
                which = 1 - which;
                exec.follow(&plans[which]).expect("follow");
            }
        })
    });
    c.bench_function("sim_step_in_episode_seen_6_8", |b| {
        b.iter(|| sim.step().expect("a step"))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
