//! The control rate allocates nothing of ours: a 1 kHz loop of `command_with_acceleration`,
//! `step`, `joint_positions_into` and `joint_velocities_into` (what the controller does each
//! millisecond) counted by a counting global allocator, against the same loop's allocations
//! inside rapier's own step (the floor this crate cannot lower).

mod common;
use common::*;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use astra_physics::{Sim, SimOptions};

struct Counting;

thread_local! {
    /// Allocations of this thread while counting is on (other test threads are not counted).
    static COUNT: Cell<Option<u64>> = const { Cell::new(None) };
}

fn counted() {
    // `try_with`: the allocator also runs while thread-locals are torn down.
    let _ = COUNT.try_with(|c| {
        if let Some(n) = c.get() {
            c.set(Some(n + 1));
        }
    });
}

// SAFETY: every call is forwarded to the system allocator with the same layout; the counter
// is only a statistic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        counted();
        // SAFETY: the caller's layout, unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        counted();
        // SAFETY: the caller's layout, unchanged.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        counted();
        // SAFETY: the caller's pointer and layout, unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's pointer and layout, unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations made by `f`.
fn allocations(f: impl FnOnce()) -> u64 {
    COUNT.with(|c| c.set(Some(0)));
    f();
    COUNT.with(|c| c.replace(None)).unwrap_or(0)
}

#[test]
fn the_control_loop_allocates_only_inside_rapier() {
    let panda = astra_robots::panda();
    let q0 = ready();
    let mut sim = Sim::new(&panda, &tabletop(), &q0, &SimOptions::default()).unwrap();
    let n = q0.len();
    let (mut q, mut qd) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let mut target = q0.clone();
    let mut velocity = vec![0.0; n];
    let accel = vec![0.0; n];
    // A slow sine on joint 0 so the feed-forward's velocity terms run too.
    let mut tick = |sim: &mut Sim, k: usize| {
        let t = k as f64 * 1e-3;
        target[0] = q0[0] + 0.1 * (t * 2.0).sin();
        velocity[0] = 0.2 * (t * 2.0).cos();
        sim.command_with_acceleration(&target, &velocity, &accel)
            .unwrap();
        sim.step().unwrap();
        sim.joint_positions_into(&mut q);
        sim.joint_velocities_into(&mut qd);
    };
    // Warm-up: rapier sizes its buffers in the first steps.
    for k in 0..200 {
        tick(&mut sim, k);
    }
    let ours = allocations(|| {
        for k in 200..1200 {
            tick(&mut sim, k);
        }
    });
    // The same steps with nothing of ours around them (no commands, no feed-forward): rapier's
    // own step.
    let plain = SimOptions {
        gravity_compensation: false,
        inertia_feedforward: false,
        ..SimOptions::default()
    };
    let mut bare = Sim::new(&panda, &tabletop(), &q0, &plain).unwrap();
    for _ in 0..200 {
        bare.step().unwrap();
    }
    let rapier = allocations(|| {
        for _ in 0..1000 {
            bare.step().unwrap();
        }
    });
    println!("1000 control ticks: {ours} allocations; 1000 bare steps: {rapier}");
    assert!(
        ours <= rapier,
        "the control loop allocates {ours} times in 1000 ticks, rapier's bare step {rapier}"
    );
}
