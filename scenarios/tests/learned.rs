//! Astra as a policy of the runner: observations become the dataset's tokens, decisions come
//! from the KV-cached session, bins become keyposes; mismatched models are refused.

use astra_policy::{Astra, Config, configs, device};
use astra_scenarios::episode::{Observation, Policy, run_episode};
use astra_scenarios::language::vocabulary;
use astra_scenarios::learned::AstraPolicy;
use astra_scenarios::sample::{Placement, draw};
use astra_scenarios::{ActionSpace, Suite};

fn suite() -> Suite {
    Suite::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/suites/train.toml")).unwrap()
}

/// A small model with the dataset's layout (the shipped small configuration, fewer layers).
fn model() -> Astra {
    model_with(astra_scenarios::dataset::OBJECT_FEATURES.len())
}

/// The same with `objects` object features.
fn model_with(objects: usize) -> Astra {
    let mut c = Config::from_toml(configs::ASTRA_19M, "astra-19m.toml")
        .unwrap()
        .model;
    c.object_features = objects;
    c.layers = 1;
    c.width = 32;
    c.heads = 2;
    c.cdl_dim = 8;
    Astra::seeded(&c, 1, &device()).unwrap()
}

#[test]
fn an_astra_policy_drives_an_episode_to_its_end() {
    let suite = suite();
    let split = &suite.splits[0];
    let task = suite.split_tasks(split).next().unwrap();
    let setup = draw(&suite, split, task, 3, &Placement::default()).unwrap();
    let interior = suite
        .catalogue
        .container(&task.container.object)
        .unwrap()
        .interior();
    let proto = AstraPolicy::new(
        model(),
        vocabulary(&suite.catalogue),
        suite.catalogue.clone(),
        ActionSpace::default(),
    )
    .unwrap();
    let mut policy = proto.fresh();
    let record = run_episode(
        &astra_robots::panda(),
        &setup,
        interior,
        &mut policy,
        &astra_scenarios::episode::EpisodeParams {
            max_decision_steps: 3,
            time_limit_s: 20.0,
            ..astra_scenarios::episode::EpisodeParams::of(&suite)
        },
        &mut |_| {},
    )
    .unwrap();
    assert!(
        !record.steps.is_empty() && record.steps.len() <= 3,
        "{} decisions",
        record.steps.len()
    );
    // Every action is the centre of its bins (what the policy decodes), not just a pose in
    // the box.
    let space = ActionSpace::default();
    for s in &record.steps {
        let bins = space.discretise(&s.action).unwrap();
        let centre = space.continuous(&bins).unwrap();
        let d = (centre.pose.translation.vector - s.action.pose.translation.vector).norm();
        let r = centre
            .pose
            .rotation
            .rotation_to(&s.action.pose.rotation)
            .angle();
        assert!(
            d < 1e-9 && r < 1e-9,
            "{:?} is {d} m, {r} rad off its bins",
            s.action
        );
    }
    // The first decision is what the model answers for the first observation on its own: the
    // runner hands the policy the episode's prompt and observation.
    let mut alone = proto.fresh();
    let first = &record.steps[0].observation;
    alone.reset(&setup.prompt, first);
    let a = alone.act(&[], first).unwrap();
    assert_eq!(
        space.discretise(&a).unwrap(),
        space.discretise(&record.steps[0].action).unwrap()
    );
}

#[test]
fn acting_before_reset_and_mismatched_models_are_errors() {
    let suite = suite();
    let vocab = vocabulary(&suite.catalogue);
    let mut p = AstraPolicy::new(
        model(),
        vocab.clone(),
        suite.catalogue.clone(),
        ActionSpace::default(),
    )
    .unwrap();
    let obs = Observation {
        time: 0.0,
        q: vec![0.0; 9],
        tcp: nalgebra::IsometryMatrix3::identity(),
        gripper_width: 0.08,
        grasped: false,
        // One object, so that a token's features are counted against the model's.
        objects: vec![astra_scenarios::episode::ObjectObservation {
            name: "red_apple".into(),
            kind: "apple".into(),
            color: "red".into(),
            size: astra_scenarios::catalogue::Size::Regular,
            scale: 1.0,
            stretch: 1.0,
            is_container: false,
            pose: nalgebra::IsometryMatrix3::translation(0.5, 0.0, 0.036),
            velocity: nalgebra::Vector3::zeros(),
        }],
        held: None,
    };
    assert!(p.act(&[], &obs).unwrap_err().contains("reset"));
    p.reset("pick the red apple and place it into the blue bin", &obs);
    assert!(p.act(&[], &obs).is_ok());
    let tiny = Config::from_toml(configs::TINY, "tiny.toml").unwrap().model;
    let err = AstraPolicy::new(
        Astra::seeded(&tiny, 0, &device()).unwrap(),
        vocab,
        suite.catalogue.clone(),
        ActionSpace::default(),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("action bins"), "{err}");
    // A checkpoint of an older layout (11 object features, before `grasp_yaw`; 12, before
    // `grasp_z` and `bottom_z`) still acts on the first 11 or 12 of each token; 13 fits no
    // layout.
    for older in astra_scenarios::dataset::OLDER_OBJECT_FEATURES {
        let mut legacy = AstraPolicy::new(
            model_with(older),
            vocabulary(&suite.catalogue),
            suite.catalogue.clone(),
            ActionSpace::default(),
        )
        .unwrap();
        legacy.reset("pick the red apple and place it into the blue bin", &obs);
        assert!(legacy.act(&[], &obs).is_ok(), "{older} features");
    }
    let err = AstraPolicy::new(
        model_with(13),
        vocabulary(&suite.catalogue),
        suite.catalogue.clone(),
        ActionSpace::default(),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("object features"), "{err}");
}

/// A checkpoint that reads its positions between bins ([`astra_policy::config::Readout`])
/// acts as the same weights read at bin centres but for x, y, z, each moved by at most half
/// a bin toward a neighbour (and moved: a random model's distributions are never one-hot).
#[test]
fn an_interpolated_readout_moves_positions_within_half_a_bin() {
    let suite = suite();
    let split = &suite.splits[0];
    let task = suite.split_tasks(split).next().unwrap();
    let setup = draw(&suite, split, task, 3, &Placement::default()).unwrap();
    let centre = model();
    let mut c = centre.config().clone();
    c.readout = astra_policy::config::Readout::Interpolated;
    let interpolated = Astra::seeded(&c, 1, &device()).unwrap();
    let space = ActionSpace::default();
    let half = space.half_widths();
    let interior = suite
        .catalogue
        .container(&task.container.object)
        .unwrap()
        .interior();
    let panda = astra_robots::panda();
    let observation = astra_scenarios::episode::Episode::new(
        &panda,
        setup.clone(),
        interior,
        &astra_scenarios::episode::EpisodeParams::of(&suite),
    )
    .unwrap()
    .observation()
    .clone();
    let act = |m: Astra| {
        let mut p = AstraPolicy::new(
            m,
            vocabulary(&suite.catalogue),
            suite.catalogue.clone(),
            space.clone(),
        )
        .unwrap();
        p.reset(&setup.prompt, &observation);
        p.act(&[], &observation).unwrap()
    };
    let (a, b) = (act(centre), act(interpolated));
    let (ta, tb) = (a.pose.translation.vector, b.pose.translation.vector);
    let mut moved = 0;
    for d in 0..3 {
        assert!(
            (ta[d] - tb[d]).abs() <= half[d] + 1e-12,
            "dimension {d}: {} vs {}",
            ta[d],
            tb[d]
        );
        moved += usize::from((ta[d] - tb[d]).abs() > 1e-9);
    }
    assert!(moved > 0, "{ta} and {tb}: the readout changed nothing");
    assert!(a.pose.rotation.rotation_to(&b.pose.rotation).angle() < 1e-12);
    assert_eq!(a.gripper, b.gripper);
}
