//! Episodes with the scripted expert in the simulator: it places seen tasks, recovers from an
//! injected missed grasp, episodes are deterministic, and the success criterion means what it
//! says. (Success rates over whole suites: `astra eval`, numbers in BENCHMARKS.md.)

use astra_scenarios::episode::{EpisodeRecord, Observation, Outcome, Policy, StepRecord};
use astra_scenarios::expert::{Expert, ExpertOptions};
use astra_scenarios::sample::EpisodeSetup;
use astra_scenarios::{Keypose, Suite};

mod common;
use common::{setup, suite};

/// A whole episode (the suite's decision budget).
fn run(suite: &Suite, setup: &EpisodeSetup, policy: &mut dyn Policy) -> EpisodeRecord {
    common::run(suite, setup, policy, suite.max_decision_steps)
}

fn expert(suite: &Suite, options: ExpertOptions) -> Expert {
    Expert::new(suite.catalogue.clone(), options)
}

/// A short evaluation: three seen tasks of the three difficulty levels, with distractors,
/// through the Controller (every command checked, re-planned from the measured state each
/// tick): placed, no safe stop, deterministic, every object observed.
#[test]
fn the_expert_places_seen_tasks() {
    let suite = suite();
    for (task, seed) in [
        ("white_ball_into_blue_bin", 3),
        ("yellow_banana_into_gray_box", 4),
        ("red_cube_into_blue_bin", 5),
    ] {
        let s = setup(&suite, "seen_2_4", task, seed);
        let r = run(&suite, &s, &mut expert(&suite, ExpertOptions::default()));
        assert!(
            r.success,
            "{task}: {:?} after {} steps",
            r.failure, r.decision_steps
        );
        assert!(r.grasp_attempts >= 1 && r.decision_steps >= 7);
        assert!(r.failure.is_none());
        assert!(
            r.steps
                .iter()
                .all(|st| !matches!(st.outcome, Outcome::Stopped(_))),
            "{task}: {:?}",
            outcomes(&r)
        );
        let again = run(&suite, &s, &mut expert(&suite, ExpertOptions::default()));
        assert_eq!(again.sim_time_s, r.sim_time_s, "{task}");
        assert_eq!(outcomes(&again), outcomes(&r), "{task}");
        // The policy sees every object on the table: the target, each distractor (2-4 here)
        // and the container, each as it stands.
        let first = &r.steps[0].observation;
        let seen: Vec<&str> = first.objects.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(seen.len(), s.scene.objects.len() + 1, "{task}: {seen:?}");
        assert!(seen.len() >= 2 + 2, "{task}: {seen:?}");
        for b in &s.scene.objects {
            let o = first
                .object(&b.name)
                .expect("every scene object is observed");
            assert!((o.pose.translation.vector - b.pose.translation.vector).norm() < 0.01);
        }
    }
}

fn outcomes(r: &EpisodeRecord) -> Vec<Outcome> {
    r.steps.iter().map(|s| s.outcome.clone()).collect()
}

/// The first grasp is moved beside the object: it closes on nothing, the expert notices
/// (the gripper reports no grasp) and grasps again.
#[test]
fn an_injected_missed_grasp_is_noticed_and_regrasped() {
    let suite = suite();
    let s = setup(&suite, "seen_0", "red_apple_into_blue_bin", 11);
    let options = ExpertOptions {
        miss_first: 1,
        ..ExpertOptions::default()
    };
    let r = run(&suite, &s, &mut expert(&suite, options));
    assert!(r.success, "{:?}", r.failure);
    assert_eq!(r.grasp_attempts, 2, "one miss, one grasp");
    assert_eq!(r.regrasps, 1);
}

#[test]
fn the_same_seed_gives_the_same_episode() {
    let suite = suite();
    let a = setup(&suite, "seen_2_4", "green_apple_into_gray_box", 21);
    let b = setup(&suite, "seen_2_4", "green_apple_into_gray_box", 21);
    assert_eq!(a.prompt, b.prompt);
    let ra = run(&suite, &a, &mut expert(&suite, ExpertOptions::default()));
    let rb = run(&suite, &b, &mut expert(&suite, ExpertOptions::default()));
    assert_eq!(ra.decision_steps, rb.decision_steps);
    assert_eq!(ra.sim_time_s.to_bits(), rb.sim_time_s.to_bits());
    for (x, y) in ra
        .final_observation
        .objects
        .iter()
        .zip(&rb.final_observation.objects)
    {
        let (p, q) = (x.pose.translation.vector, y.pose.translation.vector);
        assert!(
            p.iter()
                .zip(q.iter())
                .all(|(u, v)| u.to_bits() == v.to_bits()),
            "{}",
            x.name
        );
    }
    let c = setup(&suite, "seen_2_4", "green_apple_into_gray_box", 22);
    assert_ne!(
        a.scene.body(&a.target).unwrap().pose,
        c.scene.body(&c.target).unwrap().pose
    );
}

/// An episode stepped by hand ([`Episode`]) with the expert's keyposes is the episode
/// [`run_episode`] runs (bit for bit), and a step after its end is refused with the reason.
#[test]
fn an_episode_stepped_by_hand_is_the_run_episode_and_ends_there() {
    use astra_scenarios::episode::{Episode, EpisodeError, EpisodeParams};
    let suite = suite();
    let setup = setup(&suite, "seen_2_4", "red_apple_into_blue_bin", 3);
    let whole = run(
        &suite,
        &setup,
        &mut expert(&suite, ExpertOptions::default()),
    );
    assert!(whole.success);
    let interior = suite
        .catalogue
        .container(&setup.task.container.object)
        .unwrap()
        .interior();
    let model = astra_robots::panda();
    let mut episode =
        Episode::new(&model, setup.clone(), interior, &EpisodeParams::of(&suite)).unwrap();
    let mut policy = expert(&suite, ExpertOptions::default());
    policy.reset(&setup.prompt, episode.observation());
    let mut on_step_calls = 0;
    while !episode.is_over() {
        let k = policy.act(episode.steps(), episode.observation()).unwrap();
        let before = episode.observation().time;
        let record = episode
            .step(k.clone(), None, &mut |_| on_step_calls += 1)
            .unwrap();
        assert_eq!(record.action, k);
        assert!(episode.observation().time > before);
    }
    assert!(episode.succeeded() && episode.limit().is_none());
    let k = policy.act(episode.steps(), episode.observation()).unwrap();
    match episode.step(k, None, &mut |_| {}) {
        Err(EpisodeError::Over(why)) => assert_eq!(why, "it succeeded"),
        other => panic!(
            "a step after success: {:?}",
            other.map(|r| r.outcome.clone())
        ),
    }
    let stepped = episode.record(None);
    assert_eq!(stepped.decision_steps, whole.decision_steps);
    assert_eq!(stepped.grasp_attempts, whole.grasp_attempts);
    assert_eq!(stepped.sim_time_s.to_bits(), whole.sim_time_s.to_bits());
    assert!(
        (on_step_calls as f64 * 0.001 - stepped.sim_time_s).abs() < 1e-6,
        "on_step runs once per 1 ms step: {on_step_calls} calls, {} s",
        stepped.sim_time_s
    );
    for (a, b) in stepped.steps.iter().zip(&whole.steps) {
        assert_eq!((&a.action, &a.outcome), (&b.action, &b.outcome));
        assert_eq!(a.observation, b.observation);
    }
    assert_eq!(stepped.final_observation, whole.final_observation);
    // The decision budget: an episode that runs out of decisions says so.
    let mut short = Episode::new(
        &model,
        setup.clone(),
        interior,
        &EpisodeParams {
            max_decision_steps: 2,
            ..EpisodeParams::of(&suite)
        },
    )
    .unwrap();
    let mut policy = expert(&suite, ExpertOptions::default());
    policy.reset(&setup.prompt, short.observation());
    for _ in 0..2 {
        let k = policy.act(short.steps(), short.observation()).unwrap();
        short.step(k, None, &mut |_| {}).unwrap();
    }
    assert!(short.is_over() && !short.succeeded());
    let why = "no success after 2 decisions";
    assert_eq!(short.limit().as_deref(), Some(why));
    let k = policy.act(short.steps(), short.observation()).unwrap();
    assert!(matches!(short.step(k, None, &mut |_| {}), Err(EpisodeError::Over(w)) if w == why));
    assert_eq!(short.record(None).failure.as_deref(), Some(why));
}

/// A policy that never acts.
struct Idle;

impl Policy for Idle {
    fn reset(&mut self, _: &str, _: &Observation) {}
    fn act(&mut self, _: &[StepRecord], _: &Observation) -> Result<Keypose, String> {
        Err("idle".into())
    }
}

/// The target resting inside the container counts as success before any decision; on the
/// table, or dropped beside the container, it does not.
#[test]
fn success_means_resting_inside_the_container_released() {
    let suite = suite();
    let mut s = setup(&suite, "seen_0", "red_cube_into_blue_bin", 2);
    let r = run(&suite, &s, &mut Idle);
    assert!(!r.success);
    assert_eq!(r.failure.as_deref(), Some("the policy gave up: idle"));
    let bin = s.scene.body(&s.container).unwrap().pose;
    let cube = s
        .scene
        .objects
        .iter_mut()
        .find(|b| b.name == s.target)
        .unwrap();
    // On the bin's floor (1 cm), at its centre.
    cube.pose.translation.vector = bin.translation.vector + nalgebra::Vector3::new(0.0, 0.0, 0.036);
    let r = run(&suite, &s, &mut Idle);
    assert!(r.success, "{:?}", r.failure);
    assert_eq!(r.decision_steps, 0);
    // Just outside its wall, on the table.
    let cube = s
        .scene
        .objects
        .iter_mut()
        .find(|b| b.name == s.target)
        .unwrap();
    let outward = bin.rotation * nalgebra::Vector3::new(0.17, 0.0, 0.0);
    cube.pose.translation.vector =
        bin.translation.vector + outward + nalgebra::Vector3::new(0.0, 0.0, 0.025);
    let r = run(&suite, &s, &mut Idle);
    assert!(!r.success);
}

/// Keyposes played in order; then it gives up.
struct Script(std::vec::IntoIter<Keypose>);

impl Policy for Script {
    fn reset(&mut self, _: &str, _: &Observation) {}
    fn act(&mut self, _: &[StepRecord], _: &Observation) -> Result<Keypose, String> {
        self.0.next().ok_or_else(|| "the script ended".into())
    }
}

/// A hand closed 4 cm under the clean grasp of a large lemon, turned 49° from it (the bins
/// a policy that never saw the size chose in `unseen_all`): the lemon jams against the hand,
/// the plan of the lift starts in collision, and lifting the hand 3 cm at a time out of the
/// contact (the lemon rising with it: carried, planned as attached) lets the lift be planned
/// and carry the lemon up; no keypose fails to plan.
#[test]
fn a_hand_closed_deep_in_a_large_object_still_lifts_it() {
    let suite = suite();
    let s = setup(
        &suite,
        "unseen_all",
        "large_pink_lemon_into_cyan_bowl",
        12876328907214874345,
    );
    let space = astra_scenarios::ActionSpace::default();
    let script: Vec<Keypose> = [
        [70, 68, 14, 0, 36, 31, 1],
        [70, 68, 2, 0, 36, 31, 1],
        [70, 68, 2, 0, 36, 31, 0],
        [70, 68, 25, 71, 35, 31, 0],
        [37, 0, 25, 71, 35, 31, 0],
    ]
    .iter()
    .map(|b| space.continuous(b).unwrap())
    .collect();
    let r = run(&suite, &s, &mut Script(script.into_iter()));
    assert_eq!(r.steps.len(), 5, "{:?}", r.failure);
    for (i, step) in r.steps.iter().enumerate() {
        // The carry may lose the jammed lemon (preempted); every motion was planned.
        assert!(
            !matches!(
                step.outcome,
                astra_scenarios::episode::Outcome::PlanningFailed(_)
            ),
            "keypose {i}: {:?}",
            step.outcome
        );
    }
    let z = |k: usize| {
        r.steps[k]
            .observation
            .object(&s.target)
            .unwrap()
            .pose
            .translation
            .vector
            .z
    };
    assert!(
        z(4) > z(0) + 0.1,
        "the lemon stayed at {} m: {:?}",
        z(4),
        outcomes(&r)
    );
}

/// Seed 21's red cube shoved away from the robot's base at 1 m/s, 0.4 s into the first
/// motion (the approach over the cube), with the Controller in the loop and `policy`
/// deciding: the record, the cube's start, and (time, arm speed: the norm of the seven arm
/// joints' velocities) at every step.
fn pushed_approach(
    policy: &mut dyn Policy,
) -> (EpisodeRecord, nalgebra::Vector3<f64>, Vec<(f64, f64)>) {
    use astra_scenarios::episode::{EpisodeParams, run_episode};
    let suite = suite();
    let s = setup(&suite, "seen_0", "red_cube_into_blue_bin", 21);
    let interior = suite.catalogue.container("bin").unwrap().interior();
    let start = s.scene.body(&s.target).unwrap().pose.translation.vector;
    let mut pushed_at = None;
    let mut speeds: Vec<(f64, f64)> = Vec::new();
    let mut on_step = |sim: &mut astra_physics::Sim| {
        let v = sim.joint_velocities();
        speeds.push((sim.time(), v[..7].iter().map(|x| x * x).sum::<f64>().sqrt()));
        if pushed_at.is_none() && sim.time() >= 0.4 {
            let (x, _) = sim.object_state(&s.target).unwrap();
            let away = x.translation.vector.xy().normalize();
            let m = s.scene.body(&s.target).unwrap().mass.unwrap();
            let v = 1.0;
            sim.push_object(
                &s.target,
                nalgebra::Vector3::new(away.x, away.y, 0.0) * (m * v),
            )
            .unwrap();
            pushed_at = Some(sim.time());
        }
    };
    let params = EpisodeParams::of(&suite);
    let r = run_episode(
        &astra_robots::panda(),
        &s,
        interior,
        policy,
        &params,
        &mut on_step,
    )
    .unwrap();
    assert!(pushed_at.is_some());
    (r, start, speeds)
}

/// The lowest arm speed over the steps in `[a, b]` s.
fn min_speed(speeds: &[(f64, f64)], a: f64, b: f64) -> f64 {
    speeds
        .iter()
        .filter(|(s, _)| (a..=b).contains(s))
        .map(|&(_, v)| v)
        .fold(f64::INFINITY, f64::min)
}

/// The target is knocked away once while the arm reaches for it. With the Controller in the
/// loop the runner notices the move (more than 1 cm) during the motion, records the step as
/// interrupted, and the expert decides again at once: the next motion starts from the moving
/// arm (it never comes to rest between), and the target is grasped where it now is: placed.
#[test]
fn a_target_pushed_during_the_approach_interrupts_the_motion_and_is_regrasped() {
    let suite = suite();
    let s = setup(&suite, "seen_0", "red_cube_into_blue_bin", 21);
    let mut policy = expert(&suite, ExpertOptions::default());
    let (r, start, speeds) = pushed_approach(&mut policy);
    let first = r
        .steps
        .iter()
        .position(|st| matches!(st.outcome, Outcome::Interrupted(_)))
        .unwrap_or_else(|| panic!("no interrupted step: {:?}", outcomes(&r)));
    assert_eq!(
        first,
        0,
        "the first motion is cut short: {:?}",
        outcomes(&r)
    );
    // The arm was moving when the policy decided again, and did not stop before the next
    // motion took over (no brake to rest between the two).
    let t = r.steps[1].observation.time;
    let speed_at = |a: f64, b: f64| min_speed(&speeds, a, b);
    assert!(speed_at(t - 0.002, t) > 0.05, "at rest when deciding again");
    assert!(
        speed_at(t, t + 0.1) > 0.02,
        "the arm stopped within 0.1 s of the new decision: {} rad/s",
        speed_at(t, t + 0.1)
    );
    // While the cube still slides, every motion toward it is cut short again; the first
    // that is not goes to where the cube is then, not where it was.
    let resumed = r
        .steps
        .iter()
        .position(|st| !matches!(st.outcome, Outcome::Interrupted(_)))
        .unwrap_or_else(|| panic!("only interrupted steps: {:?}", outcomes(&r)));
    let now = r.steps[resumed]
        .observation
        .object(&s.target)
        .unwrap()
        .pose
        .translation
        .vector;
    assert!((now - start).xy().norm() > 0.02, "moved {:?}", now - start);
    let next = r.steps[resumed].action.pose.translation.vector;
    assert!(
        (next.xy() - now.xy()).norm() < 0.02,
        "the next keypose {next:?} is not over the cube at {now:?}"
    );
    assert!(r.success, "{:?}: {:?}", r.failure, outcomes(&r));
    assert_eq!(r.grasp_attempts, 1, "{:?}", outcomes(&r));
}

/// After an interrupted approach a keypose with no motion from the moving arm (out of reach):
/// the arm brakes to rest through the controller before the step is recorded as a planning
/// failure, and the expert, asked again from rest, still places the cube.
#[test]
fn no_motion_from_a_moving_arm_brakes_it_to_rest() {
    struct OutOfReachOnce(Expert, bool);
    impl Policy for OutOfReachOnce {
        fn reset(&mut self, prompt: &str, obs: &Observation) {
            self.0.reset(prompt, obs);
        }
        fn act(&mut self, history: &[StepRecord], obs: &Observation) -> Result<Keypose, String> {
            let interrupted = history
                .last()
                .is_some_and(|s| matches!(s.outcome, Outcome::Interrupted(_)));
            if interrupted && !self.1 {
                self.1 = true;
                let mut k = self.0.act(history, obs)?;
                k.pose.translation.vector.x = 2.0;
                return Ok(k);
            }
            self.0.act(history, obs)
        }
    }
    let suite = suite();
    let mut policy = OutOfReachOnce(expert(&suite, ExpertOptions::default()), false);
    let (r, _, speeds) = pushed_approach(&mut policy);
    let failed = r
        .steps
        .iter()
        .position(|st| matches!(st.outcome, Outcome::PlanningFailed(_)))
        .unwrap_or_else(|| panic!("no planning failure: {:?}", outcomes(&r)));
    assert!(matches!(
        r.steps[failed - 1].outcome,
        Outcome::Interrupted(_)
    ));
    let (t0, t1) = (
        r.steps[failed].observation.time,
        r.steps[failed + 1].observation.time,
    );
    assert!(
        min_speed(&speeds, t0 - 0.002, t0) > 0.05,
        "at rest when the keypose came"
    );
    assert!(t1 > t0 + 0.01, "no time passed braking: {t0} s to {t1} s");
    assert!(
        min_speed(&speeds, t1 - 0.002, t1) < 0.01,
        "still moving after the failure"
    );
    assert!(r.success, "{:?}: {:?}", r.failure, outcomes(&r));
}

/// The disturbed_target split (suites/disturbed.toml): every episode's target is moved once, 3-8 cm, before the
/// hand first closes, the same way for the same seed; the expert with the Controller in the
/// loop still places it, and the record says when, how far, and how long until the hand held
/// the target again.
#[test]
fn a_disturbed_target_is_moved_once_before_the_first_close_and_recovered() {
    let suite = Suite::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/suites/disturbed.toml"
    ))
    .unwrap();
    let split = suite.split("disturbed_target").unwrap();
    assert!(split.disturbance.is_some());
    for (task, seed) in [
        ("red_cube_into_blue_bin", 31),
        ("white_ball_into_blue_bin", 32),
    ] {
        let s = setup(&suite, "disturbed_target", task, seed);
        let Some(astra_scenarios::sample::DrawnDisturbance::Target { distance, .. }) =
            s.disturbance
        else {
            panic!("no disturbance drawn");
        };
        assert!((0.03..=0.08).contains(&distance), "{distance}");
        let run = || {
            common::run(
                &suite,
                &s,
                &mut expert(&suite, ExpertOptions::default()),
                suite.max_decision_steps,
            )
        };
        let r = run();
        let d = r.disturbance.clone().expect("a disturbance record");
        let at = d.at_s.expect("it happened");
        assert_eq!(d.moved_m, distance, "{task}: moved the drawn distance");
        // Before the first close: every close decision came after it.
        let first_close = r
            .steps
            .iter()
            .find(|st| st.action.gripper == astra_scenarios::Gripper::Close)
            .map(|st| st.observation.time)
            .unwrap();
        assert!(
            at <= first_close + 1e-9,
            "{task}: at {at} s, first close at {first_close} s"
        );
        // The target is where it was moved: the step after the move sees it `distance` away.
        let before = s.scene.body(&s.target).unwrap().pose.translation.vector;
        let after = r
            .steps
            .iter()
            .find(|st| st.observation.time > at)
            .map(|st| {
                st.observation
                    .object(&s.target)
                    .unwrap()
                    .pose
                    .translation
                    .vector
            })
            .unwrap();
        assert!(
            ((after - before).xy().norm() - distance).abs() < 0.01,
            "{task}: moved {:.3} m, drawn {distance:.3}",
            (after - before).xy().norm()
        );
        assert!(r.success, "{task}: {:?} {:?}", r.failure, outcomes(&r));
        let t = d.recovered_s.expect("held again");
        assert!(t > 0.0 && t < r.sim_time_s, "{task}: {t}");
        let again = run();
        assert_eq!(again.disturbance, r.disturbance, "{task}: deterministic");
    }
}

/// The disturbed_grasp split: the carried target is knocked out of the hand once; the motion
/// carrying it is preempted, the expert grasps it again from the table and places it; the
/// record says when and how long until the hand held it again.
#[test]
fn a_target_knocked_out_of_the_hand_during_the_carry_is_regrasped() {
    let suite = Suite::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/suites/disturbed.toml"
    ))
    .unwrap();
    for (task, seed) in [
        ("red_cube_into_blue_bin", 41),
        ("green_apple_into_gray_box", 43),
    ] {
        let s = setup(&suite, "disturbed_grasp", task, seed);
        let r = common::run(
            &suite,
            &s,
            &mut expert(&suite, ExpertOptions::default()),
            suite.max_decision_steps,
        );
        let d = r.disturbance.clone().expect("a disturbance record");
        assert_eq!(d.kind, "grasp");
        let at = d.at_s.expect("it happened");
        // The step under way when it happened was preempted, and a second grasp followed.
        let during = r
            .steps
            .iter()
            .zip(r.steps.iter().skip(1).map(|s| s.observation.time))
            .find(|(st, end)| st.observation.time <= at && at < *end)
            .map(|(st, _)| st.outcome.clone());
        assert_eq!(
            during,
            Some(Outcome::Preempted),
            "{task}: {:?}",
            outcomes(&r)
        );
        assert!(r.grasp_attempts >= 2, "{task}: {:?}", outcomes(&r));
        assert!(r.success, "{task}: {:?} {:?}", r.failure, outcomes(&r));
        let t = d.recovered_s.expect("held again");
        assert!(t > 0.0, "{task}: {t}");
    }
}

/// Bad input: a grasp disturbance that throws the ball off the table (2 m/s). The episode
/// goes on and ends with a named failure within its limits; it does not panic or hang.
#[test]
fn a_target_thrown_off_the_table_ends_the_episode_with_a_named_failure() {
    let mut suite = Suite::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/suites/disturbed.toml"
    ))
    .unwrap();
    let split = suite
        .splits
        .iter_mut()
        .find(|s| s.name == "disturbed_grasp")
        .unwrap();
    split.disturbance = Some(astra_scenarios::suite::Disturbance::Grasp { speed: [2.0, 2.0] });
    let s = setup(&suite, "disturbed_grasp", "white_ball_into_blue_bin", 44);
    let r = common::run(
        &suite,
        &s,
        &mut expert(&suite, ExpertOptions::default()),
        suite.max_decision_steps,
    );
    assert!(r.disturbance.as_ref().is_some_and(|d| d.at_s.is_some()));
    assert!(!r.success);
    let fell = r
        .final_observation
        .object(&s.target)
        .map(|o| o.pose.translation.vector.z);
    assert!(fell.is_none_or(|z| z < -0.1), "the ball is at {fell:?}");
    assert!(r.failure.is_some(), "a named failure");
    assert!(
        r.sim_time_s <= suite.time_limit_s + 5.0,
        "{} s",
        r.sim_time_s
    );
    assert!(r.decision_steps <= suite.max_decision_steps);
}

/// The disturbed_arm split: the hand is bumped once while the arm moves (40-80 N for 50 ms);
/// the expert still places the target, and the record says when.
#[test]
fn a_bumped_arm_rides_it_out_and_places_the_target() {
    let suite = Suite::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/suites/disturbed.toml"
    ))
    .unwrap();
    for (task, seed) in [
        ("red_cube_into_blue_bin", 51),
        ("white_ball_into_blue_bin", 52),
    ] {
        let s = setup(&suite, "disturbed_arm", task, seed);
        let Some(astra_scenarios::sample::DrawnDisturbance::Arm { at_s, force, .. }) =
            s.disturbance
        else {
            panic!("no arm disturbance drawn");
        };
        assert!((40.0..=80.0).contains(&force));
        let r = common::run(
            &suite,
            &s,
            &mut expert(&suite, ExpertOptions::default()),
            suite.max_decision_steps,
        );
        let d = r.disturbance.clone().expect("a disturbance record");
        assert_eq!(d.kind, "arm");
        let at = d.at_s.expect("it happened");
        assert!(at >= at_s, "{task}: at {at} s, due {at_s} s");
        assert!(r.success, "{task}: {:?} {:?}", r.failure, outcomes(&r));
    }
}

/// A decision that repeats the keypose of the motion just cut short (the policy saw the object
/// move and kept its goal) is not cut short again by the same object, while a new goal is
/// watched as before: the cube pushed during the approach still slides when the repeated
/// approach runs, and that motion ends `Reached`.
#[test]
fn a_repeated_keypose_after_an_interruption_is_not_cut_short_again() {
    struct RepeatOnce(Expert, Option<usize>);
    impl Policy for RepeatOnce {
        fn reset(&mut self, prompt: &str, obs: &Observation) {
            self.0.reset(prompt, obs);
        }
        fn act(&mut self, history: &[StepRecord], obs: &Observation) -> Result<Keypose, String> {
            if self.1.is_none()
                && let Some(last) = history.last()
                && matches!(last.outcome, Outcome::Interrupted(_))
            {
                self.1 = Some(history.len());
                return Ok(last.action.clone());
            }
            self.0.act(history, obs)
        }
    }
    let suite = suite();
    let mut policy = RepeatOnce(expert(&suite, ExpertOptions::default()), None);
    let (r, _, _) = pushed_approach(&mut policy);
    let repeated = policy
        .1
        .unwrap_or_else(|| panic!("no interrupted step: {:?}", outcomes(&r)));
    assert!(
        same_xy(&r.steps[repeated - 1].action, &r.steps[repeated].action),
        "not the same keypose"
    );
    assert!(
        !matches!(r.steps[repeated].outcome, Outcome::Interrupted(_)),
        "the repeated keypose was cut short again: {:?}",
        outcomes(&r)
    );
    // The object did move during it by more than the threshold: only the repeat spared it.
    let at = |i: usize| {
        r.steps[i]
            .observation
            .object("red_cube")
            .unwrap()
            .pose
            .translation
            .vector
    };
    let moved = (at(repeated + 1) - at(repeated)).xy().norm();
    assert!(
        moved > 0.01,
        "the cube moved only {moved} m during the repeat"
    );
}

fn same_xy(a: &Keypose, b: &Keypose) -> bool {
    (a.pose.translation.vector - b.pose.translation.vector).norm() < 1e-9
}

/// A guard on the expert's success rate: a small fixed-seed evaluation (3 episodes of each of
/// the 8 evaluation splits, seed 77) with a floor below its rate (99 % in BENCHMARKS.md; 24/24
/// here), at 22/24, so that a regression fails here: grasps 2 cm off centre place 19/24.
#[test]
fn the_expert_passes_a_small_fixed_seed_evaluation() {
    let suite = suite();
    let catalogue = suite.catalogue.clone();
    let make = move |_seed: u64| -> Box<dyn Policy> {
        Box::new(Expert::new(catalogue.clone(), ExpertOptions::default()))
    };
    let (mut successes, mut episodes) = (0, 0);
    let mut failed = Vec::new();
    for split in &suite.splits {
        let records = astra_scenarios::eval::evaluate_split(
            &suite,
            &split.name,
            &[0, 1, 2],
            77,
            &make,
            &|_, _| {},
        )
        .unwrap();
        for r in records {
            // Results group episodes by the difficulty the suite gives the task.
            assert_eq!(
                astra_scenarios::eval::target_difficulty(&r, &suite.catalogue),
                Some(suite.task(&r.task).unwrap().difficulty),
                "{}",
                r.task
            );
            episodes += 1;
            if r.success {
                successes += 1;
            } else {
                failed.push(format!(
                    "{} {} seed {}: {:?}",
                    r.split, r.task, r.seed, r.failure
                ));
            }
        }
    }
    eprintln!("measured: the expert placed {successes}/{episodes}; failed: {failed:?}");
    assert_eq!(episodes, 24);
    assert!(successes >= 22, "{successes}/{episodes}: {failed:?}");
}

/// A descent whose fingers land on the target's edge (1 cm of grasp noise) pushes it more than
/// 1 cm: that is the hand's doing, so the motion goes on (it used to be cut short at every
/// centimetre, 18 times here, until the decisions ran out); the expert then regrasps and
/// places the strawberry.
#[test]
fn an_object_the_fingers_push_does_not_cut_the_motion_short() {
    let suite = suite();
    let s = setup(&suite, "seen_0", "red_strawberry_into_blue_bin", 22);
    let mut policy = expert(
        &suite,
        ExpertOptions {
            seed: 22,
            grasp_noise: (0.01, 0.0),
            ..ExpertOptions::default()
        },
    );
    let r = run(&suite, &s, &mut policy);
    assert!(
        r.steps
            .iter()
            .all(|st| !matches!(st.outcome, Outcome::Interrupted(_))),
        "{:?}",
        outcomes(&r)
    );
    assert!(r.success, "{:?} {:?}", r.failure, outcomes(&r));
}

/// `raise_grasps`: a grasp goal 3 cm below the expert's clean grasp of the 17 cm bottle puts
/// the palm on the bottle's top; asked to, the executor moves it back up its approach axis
/// (and says by how much), and not otherwise; the expert's own grasps are never raised, so a
/// whole expert episode is the same with it on.
#[test]
fn a_grasp_goal_too_low_for_a_tall_object_is_raised_when_asked() {
    use astra_scenarios::episode::{Episode, EpisodeParams};
    let suite = suite();
    let setup = setup(
        &suite,
        "unseen_shape",
        "blue_bottle_into_blue_bin",
        6692001436169377299,
    );
    let interior = suite
        .catalogue
        .container(&setup.task.container.object)
        .unwrap()
        .interior();
    let model = astra_robots::panda();
    let tcp = |e: &Episode| e.observation().tcp.translation.vector;
    let bottle = |e: &Episode| {
        e.observation()
            .object(&setup.target)
            .expect("the bottle")
            .pose
            .translation
            .vector
    };
    let mut wholes = Vec::new();
    for raise in [false, true] {
        let params = EpisodeParams {
            raise_grasps: raise,
            ..EpisodeParams::of(&suite)
        };
        // The expert's whole episode: nothing raised, the same steps either way.
        let mut whole = Episode::new(&model, setup.clone(), interior, &params).unwrap();
        let mut policy = expert(&suite, ExpertOptions::default());
        policy.reset(&setup.prompt, whole.observation());
        while !whole.is_over() {
            let k = policy.act(whole.steps(), whole.observation()).unwrap();
            let record = whole.step(k, None, &mut |_| {}).unwrap();
            assert_eq!(record.raised_m, None, "the expert's {:?}", record.action);
        }
        assert!(
            whole.succeeded(),
            "raise_grasps {raise}: the expert places the bottle"
        );
        wholes.push(whole.record(None));
        // The pre-grasp, then the descent 3 cm below the clean grasp.
        let mut episode = Episode::new(&model, setup.clone(), interior, &params).unwrap();
        let mut policy = expert(&suite, ExpertOptions::default());
        policy.reset(&setup.prompt, episode.observation());
        let pre = policy.act(episode.steps(), episode.observation()).unwrap();
        assert_eq!(episode.step(pre, None, &mut |_| {}).unwrap().raised_m, None);
        let clean = policy.act(episode.steps(), episode.observation()).unwrap();
        let mut low = clean.clone();
        low.pose.translation.vector.z -= 0.03;
        let before = bottle(&episode);
        let record = episode
            .step(low.clone(), None, &mut |_| {})
            .unwrap()
            .clone();
        let pushed = (bottle(&episode) - before).norm();
        if raise {
            assert_eq!(record.outcome, Outcome::Reached);
            let m = record.raised_m.expect("the low grasp is raised");
            // The planner's hand (its 1 cm margin included) clears the top within a step
            // (2.5 mm) of the clean grasp's height, 2.5 cm below the top.
            assert!((0.02..=0.0325).contains(&m), "raised {m} m");
            let executed = record.executed().unwrap();
            assert!(
                (executed.pose.translation.vector.z - (low.pose.translation.vector.z + m)).abs()
                    < 1e-9
            );
            assert!((tcp(&episode) - executed.pose.translation.vector).norm() < 0.005);
            assert!(
                pushed < 0.003,
                "the bottle moved {pushed} m under the raised hand"
            );
            // At the clean grasp's height but 1.5 cm along the closing axis, one open finger
            // presses into the bottle's side (the fingers open to 4 cm either side of the
            // TCP, the bottle's radius is 2.8 cm) and the palm is clear: not raised, the
            // fingers may touch what they are to grasp.
            let mut episode = Episode::new(&model, setup.clone(), interior, &params).unwrap();
            let mut policy = expert(&suite, ExpertOptions::default());
            policy.reset(&setup.prompt, episode.observation());
            let pre = policy.act(episode.steps(), episode.observation()).unwrap();
            episode.step(pre, None, &mut |_| {}).unwrap();
            let mut beside = policy.act(episode.steps(), episode.observation()).unwrap();
            let closing = beside.pose.rotation.matrix().column(1).into_owned();
            beside.pose.translation.vector += closing * 0.015;
            let record = episode.step(beside, None, &mut |_| {}).unwrap();
            assert_eq!(record.raised_m, None, "{:?}", record.outcome);
        } else {
            // Planned as asked: the palm lands on the bottle's top, which holds the hand up
            // short of its goal (and is pushed: 4 mm here).
            assert_eq!(record.raised_m, None);
            assert!(record.executed().is_none());
            let short = tcp(&episode).z - low.pose.translation.vector.z;
            assert!(short > 0.015, "the hand stopped {short} m over its goal");
            assert!(pushed > 0.002, "the bottle moved {pushed} m");
        }
    }
    // The expert's episodes, step for step the same with raising on and off.
    let (off, on) = (&wholes[0], &wholes[1]);
    assert_eq!(off.steps.len(), on.steps.len());
    for (a, b) in off.steps.iter().zip(&on.steps) {
        assert_eq!((&a.action, &a.outcome), (&b.action, &b.outcome));
        assert_eq!(a.observation, b.observation);
    }
    assert_eq!(off.final_observation, on.final_observation);
}
