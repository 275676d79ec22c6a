//! Helpers the scenario test files share: the evaluation suite, a drawn episode, a run.
#![allow(dead_code)] // each test file uses its own subset

use astra_scenarios::Suite;
use astra_scenarios::episode::{EpisodeParams, EpisodeRecord, Policy, run_episode};
use astra_scenarios::sample::{EpisodeSetup, Placement, draw};

/// `scenarios/suites/eval.toml`.
pub fn suite() -> Suite {
    Suite::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/suites/eval.toml")).unwrap()
}

/// The episode of `task` in `split` drawn from `seed`.
pub fn setup(suite: &Suite, split: &str, task: &str, seed: u64) -> EpisodeSetup {
    draw(
        suite,
        suite.split(split).unwrap(),
        suite.task(task).unwrap(),
        seed,
        &Placement::default(),
    )
    .unwrap()
}

/// Runs `policy` on `setup` for at most `steps` decisions.
pub fn run(
    suite: &Suite,
    setup: &EpisodeSetup,
    policy: &mut dyn Policy,
    steps: usize,
) -> EpisodeRecord {
    let interior = suite
        .catalogue
        .container(&setup.task.container.object)
        .unwrap()
        .interior();
    run_episode(
        &astra_robots::panda(),
        setup,
        interior,
        policy,
        &EpisodeParams {
            max_decision_steps: steps,
            ..EpisodeParams::of(suite)
        },
        &mut |_| {},
    )
    .unwrap()
}
