//! The expert's stateless labeller (`Expert::label`, for DART and DAgger data) and the failure
//! taxonomy of `astra eval`, on real episodes in the simulator.

use astra_scenarios::Suite;
use astra_scenarios::action::{ActionSpace, Gripper};
use astra_scenarios::episode::{Actor, EpisodeRecord, Policy};
use astra_scenarios::eval::{FailureCause, classify, first_grasp_error, first_grasp_errors};
use astra_scenarios::expert::{Expert, ExpertOptions, Labelled};
use astra_scenarios::sample::EpisodeSetup;

mod common;
use common::{run, setup, suite};

/// Bins apart, wrapping around for the rotation dimensions.
fn bin_distance(a: usize, b: usize, bins: usize, circular: bool) -> usize {
    let d = a.abs_diff(b);
    if circular { d.min(bins - d) } else { d }
}

/// Successful clean-expert episodes over tasks of every grasp kind (a ball: any yaw; a banana
/// and a spatula: across the short side; a cube: either side; a bottle: round and tall), with
/// their setups.
fn clean_episodes(suite: &Suite) -> Vec<(EpisodeSetup, EpisodeRecord)> {
    [
        ("seen_2_4", "white_ball_into_blue_bin", 3),
        ("seen_2_4", "yellow_banana_into_gray_box", 4),
        ("seen_2_4", "red_cube_into_blue_bin", 5),
        ("unseen_shape", "gray_spatula_onto_white_plate", 6),
        // Tall: grasped 2.5 cm below its top, 6 cm above its centre.
        ("unseen_shape", "blue_bottle_into_blue_bin", 9),
    ]
    .into_iter()
    .map(|(split, task, seed)| {
        assert!(suite.task(task).is_some(), "{task} is not in the suite");
        let s = setup(suite, split, task, seed);
        let mut expert = Expert::new(suite.catalogue.clone(), ExpertOptions::default());
        let r = run(suite, &s, &mut expert, suite.max_decision_steps);
        assert!(r.success, "{task}: the expert failed ({:?})", r.failure);
        (s, r)
    })
    .collect()
}

/// Relabelling the clean expert's own episodes reproduces its actions: at every decision of
/// successful episodes over tasks of every grasp kind, the stateless label and the stateful
/// expert's keypose are the same gripper command and within one bin in every dimension (two
/// in z).
#[test]
fn relabelling_the_experts_own_episodes_reproduces_its_actions() {
    let suite = suite();
    let space = ActionSpace::default();
    let mut compared = 0;
    for (s, r) in clean_episodes(&suite) {
        let task = &r.task;
        let mut labeller = Expert::new(suite.catalogue.clone(), ExpertOptions::default());
        labeller.reset(&s.prompt, &r.steps[0].observation);
        for (i, step) in r.steps.iter().enumerate() {
            let label = labeller.label(&step.observation, &r.steps[..i]).unwrap();
            // Over the container with a tall load whose release height is above the carry
            // height, the expert first rises to it; the label's release band (within 2 cm of
            // that height, or below it) lets go where the hand is.
            let tcp = step.observation.tcp.translation.vector;
            let to = step.action.pose.translation.vector;
            let rises_to_release = label.gripper == Gripper::Open
                && step.action.gripper == Gripper::Close
                && (to.xy() - tcp.xy()).norm() < 0.005
                && (0.0..=0.02).contains(&(to.z - tcp.z));
            if rises_to_release {
                continue;
            }
            assert_eq!(
                label.gripper, step.action.gripper,
                "{task} step {i}: gripper"
            );
            let a = space.discretise(&step.action).unwrap();
            let b = space.discretise(&label).unwrap();
            for d in 0..7 {
                let bins = space.bins()[d];
                // The lowering height may differ by 1 cm (two z bins): an object settles in
                // the hand during the carry, and the label measures it as it is now.
                let tolerance = if d == 2 { 2 } else { 1 };
                assert!(
                    bin_distance(a[d], b[d], bins, (3..6).contains(&d)) <= tolerance,
                    "{task} step {i}: dimension {d}: the expert's bin {} vs the label's {}",
                    a[d],
                    b[d]
                );
            }
            compared += 1;
        }
    }
    assert!(compared >= 20, "only {compared} decisions compared");
}

/// The `grasp_yaw` object feature is the yaw of the expert's clean grasp: in the clean
/// expert's episodes (a ball, a banana, a cube, a spatula), at every decision before the
/// target is first in the hand, the target token's `grasp_yaw` is the yaw of the keypose the
/// expert chose (pre-grasp, descent, close), and a container's is its own yaw.
#[test]
fn the_grasp_yaw_feature_is_the_experts_grasp_yaw() {
    use astra_scenarios::dataset::{OBJECT_FEATURES, object_tokens};
    let suite = suite();
    let vocab = astra_scenarios::language::vocabulary(&suite.catalogue);
    let yaw_at = OBJECT_FEATURES
        .iter()
        .position(|f| *f == "grasp_yaw")
        .expect("a grasp_yaw feature");
    let wrapped = |a: f64| (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
    let mut compared = 0;
    for (_, r) in clean_episodes(&suite) {
        let task = &r.task;
        for (i, step) in r.steps.iter().enumerate() {
            let obs = &step.observation;
            if obs.held.is_some() || obs.grasped {
                break;
            }
            let tokens = object_tokens(obs, &vocab, &suite.catalogue);
            assert_eq!(tokens.len(), obs.objects.len());
            for (o, t) in obs.objects.iter().zip(&tokens) {
                assert_eq!(t.len(), OBJECT_FEATURES.len());
                let want = if o.name == r.target {
                    step.action.pose.rotation.euler_angles().2
                } else if o.is_container {
                    let x = o.pose.rotation.matrix().column(0);
                    x.y.atan2(x.x)
                } else {
                    continue;
                };
                let d = (wrapped(t[yaw_at]) - wrapped(want)).abs();
                let d = d.min(std::f64::consts::TAU - d);
                // A round thing's grasp turns with the measured hand: tracking error only.
                assert!(
                    d < 1e-3,
                    "{task} step {i}: {}'s grasp_yaw {} vs {want}",
                    o.name,
                    t[yaw_at]
                );
                compared += 1;
            }
        }
    }
    assert!(compared >= 16, "only {compared} yaws compared");
}

/// The `grasp_z` and `bottom_z` object features are the heights the expert's grasp and
/// release are computed from: in the clean expert's episodes (a ball, a banana, a cube, a
/// spatula) the target token's `grasp_z` is the height of the expert's close; a container's
/// are its rim and floor heights (the catalogue's interior, placed); and wherever the
/// stateless labeller lowers the carried target over the container, its height is the
/// container's `grasp_z` + (TCP − the target's `bottom_z`) + 2 cm: a sum of features.
#[test]
fn the_height_features_are_the_experts_heights() {
    use astra_scenarios::dataset::{OBJECT_FEATURES, object_tokens};
    let suite = suite();
    let vocab = astra_scenarios::language::vocabulary(&suite.catalogue);
    let at = |name: &str| {
        OBJECT_FEATURES
            .iter()
            .position(|f| *f == name)
            .expect("the feature")
    };
    let (grasp_z, bottom_z) = (at("grasp_z"), at("bottom_z"));
    let (mut closes, mut lowers, mut containers) = (0, 0, 0);
    for (s, r) in clean_episodes(&suite) {
        let task = &r.task;
        let mut labeller = Expert::new(suite.catalogue.clone(), ExpertOptions::default());
        labeller.reset(&s.prompt, &r.steps[0].observation);
        let interior = suite
            .catalogue
            .container(&s.task.container.object)
            .unwrap()
            .interior();
        let mut closed = false;
        for (i, step) in r.steps.iter().enumerate() {
            let obs = &step.observation;
            let tokens = object_tokens(obs, &vocab, &suite.catalogue);
            let find = |name: &str| {
                let k = obs.objects.iter().position(|o| o.name == name).unwrap();
                &tokens[k]
            };
            let (target, container) = (find(&r.target), find(&s.container));
            let c = obs.object(&s.container).unwrap().pose.translation.vector;
            assert!((container[grasp_z] - (c.z + interior.rim())).abs() < 1e-9);
            assert!((container[bottom_z] - (c.z + interior.floor())).abs() < 1e-9);
            containers += 1;
            if !closed && step.action.gripper == Gripper::Close {
                closed = true;
                let z = step.action.pose.translation.vector.z;
                assert!(
                    (target[grasp_z] - z).abs() < 1e-3,
                    "{task} step {i}: grasp_z {} vs the close at {z}",
                    target[grasp_z]
                );
                closes += 1;
            }
            let label = labeller.label(obs, &r.steps[..i]).unwrap();
            let l = label.pose.translation.vector;
            let over = (l.xy() - c.xy()).norm() < 1e-9;
            if closed && label.gripper == Gripper::Close && over && l.z < 0.2 {
                let tcp = obs.tcp.translation.vector.z;
                let want = container[grasp_z] + (tcp - target[bottom_z]) + 0.02;
                assert!(
                    (l.z - want).abs() < 1e-9,
                    "{task} step {i}: lowered to {} vs {want}",
                    l.z
                );
                lowers += 1;
            }
        }
    }
    assert_eq!(closes, 5, "one close per episode");
    assert!(lowers >= 4, "only {lowers} lowerings");
    assert!(containers >= 20);
}

/// DART: the expert acts with 8 mm grasp noise and 5° yaw noise, the labels stay clean:
/// while the hand is empty every label is over the target's centre, the executed keyposes are
/// not, and the records say the expert acted. And the labels move the hand on: with the open
/// hand within 2 cm of the target's centre (over it, or at its height), the label is a
/// descent or a close, or turns the hand by more than 10° to the clean grasp's nearer yaw
/// (at most 45° for a square cube, which closes across either side); never the pre-grasp
/// again where the hand already is (a cube's two closing axes, a banana's one, a ball's any).
#[test]
fn labels_of_a_noisy_expert_stay_clean() {
    let suite = suite();
    let mut near = 0;
    let mut executed_off = 0.0f64;
    for (task, seed) in [
        ("red_cube_into_blue_bin", 11),
        ("red_cube_into_blue_bin", 15),
        ("yellow_banana_into_gray_box", 13),
        ("white_ball_into_blue_bin", 14),
        // Since the simulated hand has no planning margin, fewer noisy grasps miss: two more
        // episodes keep the near-target decisions the check below counts.
        ("red_cube_into_blue_bin", 16),
        ("yellow_banana_into_gray_box", 17),
    ] {
        let s = setup(&suite, "seen_2_4", task, seed);
        let noisy = Expert::new(
            suite.catalogue.clone(),
            ExpertOptions {
                grasp_noise: (0.008, 5f64.to_radians()),
                seed,
                ..ExpertOptions::default()
            },
        );
        let clean = Expert::new(suite.catalogue.clone(), ExpertOptions::default());
        let mut policy = Labelled::new(Box::new(noisy), Actor::Expert, clean, 0.0, 1);
        let r = run(&suite, &s, &mut policy, suite.max_decision_steps);
        let mut empty_handed = 0;
        let mut lifted = false;
        for (i, step) in r.steps.iter().enumerate() {
            let label = step.label.as_ref().expect("every step is labelled");
            assert_eq!(step.actor, Some(Actor::Expert));
            let target = step
                .observation
                .object(&r.target)
                .unwrap()
                .pose
                .translation
                .vector;
            if step.observation.held.is_some() || step.observation.grasped {
                lifted = true;
            }
            if lifted {
                // Carrying, or the retreat after the release.
                continue;
            }
            // Hand empty: the label (pre-grasp, descent or close) is over the target's centre.
            empty_handed += 1;
            let off = (label.pose.translation.vector.xy() - target.xy()).norm();
            assert!(
                off < 1e-6,
                "{task}: a label {off} m off the target's centre"
            );
            executed_off =
                executed_off.max((step.action.pose.translation.vector.xy() - target.xy()).norm());
            let tcp = step.observation.tcp.translation.vector;
            let label_z = label.pose.translation.vector.z;
            if step.observation.gripper_width > 0.06
                && (tcp.xy() - target.xy()).norm() <= 0.02
                && tcp.z - target.z < 0.2
            {
                near += 1;
                // A re-alignment turns the hand to the nearer closing side: at most 45° for
                // the cube's square footprint, 90° for the others.
                let turns = step.observation.tcp.rotation.angle_to(&label.pose.rotation);
                let square = task.contains("cube");
                let max_turn = if square { 46f64 } else { 91f64 }.to_radians();
                assert!(
                    label_z < tcp.z - 0.04
                        || label.gripper == Gripper::Close
                        || (10f64.to_radians() < turns && turns <= max_turn),
                    "{task} step {i}: the open hand {:.3} m over the target's centre is sent \
                     back up to {label_z:.3} (a pre-grasp loop)",
                    tcp.z - target.z
                );
            }
        }
        assert!(
            empty_handed >= 2,
            "{task}: {empty_handed} empty-handed steps"
        );
    }
    assert!(
        near >= 8,
        "only {near} decisions with the hand near the target"
    );
    assert!(
        executed_off > 0.002,
        "the executed keyposes were not noisy ({executed_off})"
    );
}

/// The taxonomy on episodes whose failure is known: the expert succeeds (no cause); an
/// expert whose first grasp is forced beside the object, with too few decisions to regrasp,
/// missed its grasp; the same with two forced misses and decisions for both regrasped until
/// the decisions ran out; and the first grasp's distance is what was forced.
#[test]
fn the_failure_taxonomy_names_known_failures() {
    let suite = suite();
    let s = setup(&suite, "seen_2_4", "red_cube_into_blue_bin", 5);
    let mut ok = Expert::new(suite.catalogue.clone(), ExpertOptions::default());
    let r = run(&suite, &s, &mut ok, suite.max_decision_steps);
    assert!(r.success);
    assert_eq!(classify(&r), None);
    assert!(first_grasp_error(&r).unwrap() < 1e-6);
    // The clean grasp against itself: no height or yaw error either.
    let e = first_grasp_errors(&r, &suite.catalogue).unwrap();
    assert!(
        e.lateral < 1e-6 && e.height.abs() < 1e-3 && e.yaw < 1e-3,
        "{e:?}"
    );
    // A grasp turned by yaw noise (0.3 rad): the yaw error is what was turned.
    let mut turned = Expert::new(
        suite.catalogue.clone(),
        ExpertOptions {
            grasp_noise: (0.0, 0.3),
            seed: 3,
            ..ExpertOptions::default()
        },
    );
    let r = run(&suite, &s, &mut turned, 3);
    let e = first_grasp_errors(&r, &suite.catalogue).unwrap();
    assert!(
        e.yaw > 1f64.to_radians() && e.yaw <= std::f64::consts::FRAC_PI_2 && e.height.abs() < 1e-3,
        "{e:?}"
    );
    let miss = |k| {
        Expert::new(
            suite.catalogue.clone(),
            ExpertOptions {
                miss_first: k,
                ..ExpertOptions::default()
            },
        )
    };
    // Pre-grasp, grasp, close, then the regrasp's pre-grasp: decisions run out.
    let r = run(&suite, &s, &mut miss(1), 4);
    assert!(!r.success);
    assert_eq!(
        classify(&r),
        Some(FailureCause::GraspMissed),
        "{:?}",
        r.failure
    );
    // The cube is 5 cm wide: a miss clears it by 1.2 cm plus the pads' half width.
    let e = first_grasp_error(&r).unwrap();
    assert!((0.04..0.06).contains(&e), "first grasp {e} m off");
    let e = first_grasp_errors(&r, &suite.catalogue).unwrap();
    assert!((0.04..0.06).contains(&e.lateral) && e.yaw < 1e-3, "{e:?}");
    let r = run(&suite, &s, &mut miss(5), 8);
    assert!(!r.success);
    assert_eq!(classify(&r), Some(FailureCause::RegraspsExhausted));
    // Lifted, but the decisions run out before the release.
    let r = run(&suite, &s, &mut miss(0), 5);
    assert!(!r.success);
    assert_eq!(
        classify(&r),
        Some(FailureCause::NotReleased),
        "{:?}",
        r.steps.len()
    );
}

/// The policy-agnostic forced miss (`--miss-first` for learned policies) around a clean
/// expert: its first grasp closes beside the cube, as far off as the expert's own injected
/// miss, the expert notices and regrasps, and the episode succeeds.
#[test]
fn a_forced_miss_closes_beside_the_target_and_the_policy_recovers() {
    use astra_scenarios::expert::ForcedMiss;
    let suite = suite();
    let s = setup(&suite, "seen_2_4", "red_cube_into_blue_bin", 5);
    let inner = Expert::new(suite.catalogue.clone(), ExpertOptions::default());
    let mut policy = ForcedMiss::new(Box::new(inner), suite.catalogue.clone(), 1);
    let r = run(&suite, &s, &mut policy, suite.max_decision_steps);
    let e = first_grasp_error(&r).unwrap();
    assert!((0.04..0.06).contains(&e), "first grasp {e} m off");
    assert!(r.grasp_attempts >= 2, "{} grasps", r.grasp_attempts);
    assert!(r.success, "{:?}", r.failure);
}

/// The clean grasp's height comes from the shape as it is turned: a ball that rolled (any
/// rotation) is grasped at the height of a ball at rest, not over the corner of a turned
/// bounding box; a tea box lying on its side is grasped by its height lying.
#[test]
fn a_turned_ball_is_grasped_at_the_same_height_and_a_lying_box_by_its_lying_height() {
    use astra_scenarios::catalogue::Size;
    use astra_scenarios::episode::ObjectObservation;
    use nalgebra::{IsometryMatrix3, Rotation3, Translation3, Vector3};
    let suite = suite();
    let hand = IsometryMatrix3::from_parts(
        Translation3::new(0.5, 0.0, 0.3),
        Rotation3::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
    );
    let object = |kind: &str, rotation: Rotation3<f64>, z: f64| ObjectObservation {
        name: kind.into(),
        kind: kind.into(),
        color: "red".into(),
        size: Size::Regular,
        scale: 1.0,
        stretch: 1.0,
        is_container: false,
        pose: IsometryMatrix3::from_parts(Translation3::new(0.5, 0.0, z), rotation),
        velocity: Vector3::zeros(),
    };
    let grasp_z = |o: &ObjectObservation| {
        astra_scenarios::expert::clean_grasp(&suite.catalogue, o, &hand)
            .unwrap()
            .translation
            .vector
            .z
    };
    let r = suite.catalogue.object("ball").unwrap();
    let radius = {
        let b = r
            .body("probe", "red", Size::Regular, [0.0; 3], 0.0)
            .unwrap();
        let a = b.shape.compute_local_aabb();
        (a.maxs.z - a.mins.z) as f64 / 2.0
    };
    let upright = grasp_z(&object("ball", Rotation3::identity(), radius));
    for (rx, ry) in [(0.7, 0.0), (0.5, 0.9), (2.0, -1.1)] {
        let turned = grasp_z(&object(
            "ball",
            Rotation3::from_euler_angles(rx, ry, 0.3),
            radius,
        ));
        assert!(
            (turned - upright).abs() < 1e-6,
            "{rx} {ry}: {turned} vs {upright}"
        );
    }
    // A tea box on its side: its lying height decides (the pads within 2.5 cm of the top).
    let tea = suite.catalogue.object("tea_box").unwrap();
    let b = tea
        .body("probe", "green", Size::Regular, [0.0; 3], 0.0)
        .unwrap();
    let a = b.shape.compute_local_aabb();
    let (hx, hz) = (
        (a.maxs.x - a.mins.x) as f64 / 2.0,
        (a.maxs.z - a.mins.z) as f64 / 2.0,
    );
    let side = Rotation3::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0);
    let lying = grasp_z(&object("tea_box", side, hx));
    let want = hx.max(2.0 * hx - 0.025).max(0.01);
    assert!(
        (lying - want).abs() < 1e-6,
        "lying: {lying} vs {want} (standing half height {hz})"
    );
}
