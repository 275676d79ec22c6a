//! Drawing episodes: placements stay in their regions, apart, on the table; distractors
//! follow the rules; the same seed gives the same episode.

use astra_scenarios::Suite;
use astra_scenarios::sample::{Placement, draw};

#[test]
fn placements_are_apart_on_the_table_and_follow_the_rules() {
    let suite = Suite::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/suites/eval.toml")).unwrap();
    let placement = Placement::default();
    let mut counts = std::collections::HashSet::new();
    for split in &suite.splits {
        for (k, task) in suite.split_tasks(split).enumerate() {
            let seed = 1000 + k as u64;
            let s = draw(&suite, split, task, seed, &placement).unwrap();
            let n = s.scene.objects.len() - 1;
            assert!(
                (split.distractors[0]..=split.distractors[1]).contains(&n),
                "{}: {n} distractors",
                split.name
            );
            counts.insert(n);
            assert!(
                s.prompt.contains(&task.target_words())
                    && s.prompt.contains(&task.container_words())
            );
            let target = s.scene.body(&s.target).unwrap();
            assert_eq!(target.mass.map(|m| m > 0.0), Some(true));
            for b in &s.scene.objects {
                if b.name != s.target {
                    // Never the target's kind in the target's colour.
                    let same = b
                        .name
                        .ends_with(&format!("_{}_{}", task.target.color, task.target.object));
                    assert!(!same, "{} in {}", b.name, task.name);
                }
            }
            // Everything rests on the table top, within reach, and apart.
            let bodies: Vec<_> = s
                .scene
                .bodies()
                .filter(|b| b.name != "table" && b.name != "floor")
                .collect();
            for b in &bodies {
                let aabb = b
                    .shape
                    .compute_aabb(&astra_robots::geometry::to_parry_pose(&b.pose));
                assert!(
                    (aabb.mins.z as f64).abs() < 1e-4,
                    "{} floats at {}",
                    b.name,
                    aabb.mins.z
                );
                let c = b.pose.translation.vector;
                let d = c.x.hypot(c.y);
                assert!(
                    d >= placement.reach[0] - 1e-9 && d <= placement.reach[1] + 1e-9,
                    "{} at {d}",
                    b.name
                );
            }
            for (i, a) in bodies.iter().enumerate() {
                for b in &bodies[i + 1..] {
                    let d = parry3d::query::distance(
                        &astra_robots::geometry::to_parry_pose(&a.pose),
                        a.shape.as_ref(),
                        &astra_robots::geometry::to_parry_pose(&b.pose),
                        b.shape.as_ref(),
                    )
                    .unwrap()
                    .distance;
                    assert!(d > 0.005, "{} and {} are {d} m apart", a.name, b.name);
                }
            }
            // Deterministic.
            let again = draw(&suite, split, task, seed, &placement).unwrap();
            assert_eq!(again.start, s.start);
            assert_eq!(again.prompt, s.prompt);
            assert_eq!(again.scene.objects.len(), s.scene.objects.len());
            for (x, y) in again.scene.objects.iter().zip(&s.scene.objects) {
                assert_eq!(x.pose, y.pose);
            }
        }
    }
    assert!(counts.contains(&0) && counts.contains(&8), "{counts:?}");
}

/// The horizontal and vertical extents of a body as it stands.
fn extents(b: &astra_control::scene::SceneBody) -> [f64; 3] {
    let aabb = b.shape.compute_local_aabb();
    let e = aabb.maxs - aabb.mins;
    [e.x as f64, e.y as f64, e.z as f64]
}

#[test]
fn every_object_of_the_scene_is_labelled_target_distractors_then_container() {
    let suite = Suite::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/suites/eval.toml")).unwrap();
    let split = suite.split("seen_6_8").unwrap();
    let task = suite.task("red_apple_into_blue_bin").unwrap();
    for seed in 0..5 {
        let s = draw(&suite, split, task, seed, &Placement::default()).unwrap();
        let names: Vec<&str> = s.labels.iter().map(|l| l.name.as_str()).collect();
        let mut want: Vec<&str> = s.scene.objects.iter().map(|b| b.name.as_str()).collect();
        want.push(&s.container);
        assert_eq!(names, want, "seed {seed}");
        assert!(names.len() >= 6 + 2, "seed {seed}: {names:?}");
        for l in &s.labels[1..s.labels.len() - 1] {
            // A distractor's label says what its name says.
            assert!(
                l.name.ends_with(&format!("_{}_{}", l.color, l.kind)),
                "{l:?}"
            );
            assert!(!l.is_container && l.scale == 1.0, "{l:?}");
        }
        assert!(s.labels.last().is_some_and(|l| l.is_container));
    }
}

#[test]
fn a_split_with_a_scale_jitter_scales_each_object_within_it_and_keeps_targets_graspable() {
    let mut suite = Suite::builtin_train();
    let range = [0.85, 1.15];
    // The training suite's own jitter.
    assert_eq!(suite.splits[0].scale, Some(range));
    suite.splits[0].scale = Some(range);
    // Heights follow the scale alone here (the height jitter has a test of its own).
    suite.splits[0].stretch = None;
    let mut plain = Suite::builtin_train();
    plain.splits[0].scale = None;
    plain.splits[0].stretch = None;
    let placement = Placement::default();
    let mut scales = Vec::new();
    for (k, task) in suite.split_tasks(&suite.splits[0]).enumerate() {
        let seed = 40 + k as u64;
        let s = draw(&suite, &suite.splits[0], task, seed, &placement).unwrap();
        let again = draw(&suite, &suite.splits[0], task, seed, &placement).unwrap();
        assert_eq!(again.labels, s.labels, "deterministic");
        for (l, b) in s.labels.iter().zip(&s.scene.objects) {
            assert!(range[0] <= l.scale && l.scale <= range[1], "{l:?}");
            // The body is the catalogue's shape scaled by the label's factor.
            let kind = suite.catalogue.object(&l.kind).unwrap();
            let regular = kind.body("probe", &l.color, l.size, [0.0; 3], 0.0).unwrap();
            let (e, r) = (extents(b), extents(&regular));
            // Heights exactly; widths within 2 % (a bowl-shaped part keeps its wall).
            assert!(
                (e[2] / r[2] - l.scale).abs() < 1e-3,
                "{l:?}: {e:?} vs {r:?}"
            );
            for i in 0..2 {
                assert!(
                    (e[i] / r[i] / l.scale - 1.0).abs() < 0.02,
                    "{l:?}: {e:?} vs {r:?}"
                );
            }
            scales.push(l.scale);
        }
        let target = &s.labels[0];
        let width = suite
            .catalogue
            .object(&target.kind)
            .unwrap()
            .grasp_width_scaled(target.scale)
            .unwrap();
        assert!(
            width <= astra_scenarios::catalogue::MAX_GRASP_WIDTH + 1e-9,
            "{target:?}"
        );
        // Without the jitter the same seed draws the catalogue sizes.
        let p = draw(&plain, &plain.splits[0], task, seed, &placement).unwrap();
        assert!(p.labels.iter().all(|l| l.scale == 1.0));
    }
    // The factors spread over the range, not one value.
    let (lo, hi) = scales
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &s| (a.min(s), b.max(s)));
    assert!(
        lo < 0.9 && hi > 1.1,
        "{lo}..{hi} over {} objects",
        scales.len()
    );
}

/// A height jitter stretches boxes and cylinders (targets and distractors) by a factor from
/// its range, capped at `MAX_ASPECT` times the narrower side, leaves every other shape and
/// the widths alone, and the expert's grasp follows the taller body (2.5 cm under its top).
#[test]
fn a_split_with_a_height_jitter_stretches_boxes_and_cylinders_only() {
    use astra_scenarios::catalogue::MAX_ASPECT;
    use astra_scenarios::episode::ObjectObservation;
    let dir = env!("CARGO_MANIFEST_DIR");
    let train = Suite::from_file(format!("{dir}/suites/train.toml")).unwrap();
    let range = [0.8, 3.0];
    // The training suite's own height jitter.
    assert_eq!(train.splits[0].stretch, Some(range));
    let mut suite = train.clone();
    suite.splits[0].scale = None;
    let placement = Placement::default();
    let (mut stretched, mut plain, mut tall) = (0, 0, 0);
    for (k, task) in suite.split_tasks(&suite.splits[0]).enumerate() {
        for seed in [70 + k as u64, 170 + k as u64] {
            let s = draw(&suite, &suite.splits[0], task, seed, &placement).unwrap();
            for (l, b) in s.labels.iter().zip(&s.scene.objects) {
                let kind = suite.catalogue.object(&l.kind).unwrap();
                let regular = kind.body("probe", &l.color, l.size, [0.0; 3], 0.0).unwrap();
                let (e, r) = (extents(b), extents(&regular));
                for i in 0..2 {
                    assert!((e[i] - r[i]).abs() < 1e-6, "{l:?}: {e:?} vs {r:?}");
                }
                assert!(
                    (e[2] / r[2] - l.stretch).abs() < 1e-6,
                    "{l:?}: {e:?} vs {r:?}"
                );
                if !kind.stretches() {
                    assert_eq!(l.stretch, 1.0, "{l:?}");
                    plain += 1;
                    continue;
                }
                stretched += 1;
                assert!(range[0] <= l.stretch && l.stretch <= range[1], "{l:?}");
                assert!(l.stretch <= kind.max_stretch() + 1e-12, "{l:?}");
                assert!(
                    e[2] <= MAX_ASPECT * e[0].min(e[1]) + 1e-6 || l.stretch <= 1.0,
                    "{l:?}: {e:?}"
                );
                if e[2] > 0.09 {
                    tall += 1;
                }
                // The expert grasps the body as drawn: 2.5 cm under its top.
                let o = ObjectObservation::of(l, b.pose, nalgebra::Vector3::zeros());
                let hand = nalgebra::IsometryMatrix3::identity();
                let [_, grasp_z, bottom_z] =
                    astra_scenarios::expert::grasp_features(&suite.catalogue, &o, &hand);
                let (top, bottom) = (
                    b.pose.translation.z + e[2] / 2.0,
                    b.pose.translation.z - e[2] / 2.0,
                );
                assert!(
                    (bottom_z - bottom).abs() < 1e-6,
                    "{l:?}: {bottom_z} vs {bottom}"
                );
                let want = (top - 0.025).max(b.pose.translation.z).max(bottom + 0.01);
                assert!((grasp_z - want).abs() < 1e-6, "{l:?}: {grasp_z} vs {want}");
            }
        }
    }
    // Both kinds of shape occur, and some objects stand taller than any catalogue kind of
    // the training tasks (the tea box, 7 cm).
    assert!(
        stretched > 20 && plain > 20 && tall > 5,
        "{stretched} {plain} {tall}"
    );
    // Out of range, and on a shape that does not stretch: named errors.
    let text = std::fs::read_to_string(format!("{dir}/suites/train.toml")).unwrap();
    let bad = text.replace("stretch = [0.8, 3.0]", "stretch = [0.8, 9.0]");
    assert_ne!(bad, text);
    let e = Suite::from_toml_str(&bad, "bad.toml", None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`stretch` = [0.8, 9]") && e.contains("bad.toml"),
        "{e}"
    );
    let apple = suite.catalogue.object("apple").unwrap();
    let e = apple
        .body_shaped("a", "red", 1.0, 2.0, [0.0; 3], 0.0)
        .unwrap_err();
    assert!(e.contains("only boxes and cylinders stretch"), "{e}");
    assert_eq!(apple.max_stretch(), 1.0);
    let cube = suite.catalogue.object("cube").unwrap();
    assert!((cube.max_stretch() - MAX_ASPECT).abs() < 1e-9);
}

/// The training split's distractors carry only words its prompts name (and distractor-only
/// kinds), so every word the evaluation's unseen tasks add is absent from the training data;
/// the evaluation's splits still draw from the whole catalogue.
#[test]
fn training_distractors_carry_no_unseen_word() {
    use astra_scenarios::catalogue::GraspKind;
    use std::collections::HashSet;
    let dir = env!("CARGO_MANIFEST_DIR");
    let train = Suite::from_file(format!("{dir}/suites/train.toml")).unwrap();
    let eval = Suite::from_file(format!("{dir}/suites/eval.toml")).unwrap();
    let kinds: HashSet<&str> = train
        .tasks
        .iter()
        .map(|t| t.target.object.as_str())
        .collect();
    let colors: HashSet<&str> = train
        .tasks
        .iter()
        .flat_map(|t| [t.target.color.as_str(), t.container.color.as_str()])
        .collect();
    let unseen = |kind: &str, color: &str| {
        let only_distractor = train
            .catalogue
            .object(kind)
            .is_some_and(|o| o.grasp == GraspKind::None);
        !(kinds.contains(kind) || only_distractor) || !colors.contains(color)
    };
    let placement = Placement::default();
    let split = train.split("train").unwrap();
    let mut distractors = 0;
    let mut seen_words = HashSet::new();
    for (k, task) in train.split_tasks(split).enumerate() {
        for seed in 0..12 {
            let s = draw(&train, split, task, 100 * k as u64 + seed, &placement).unwrap();
            for l in s.labels.iter().skip(1).filter(|l| !l.is_container) {
                assert!(
                    !unseen(&l.kind, &l.color),
                    "{} {} in {} (seed {seed})",
                    l.color,
                    l.kind,
                    task.name
                );
                assert!(!(l.kind == task.target.object && l.color == task.target.color));
                seen_words.insert((l.kind.clone(), l.color.clone()));
                distractors += 1;
            }
        }
    }
    assert!(
        distractors > 400 && seen_words.len() > 15,
        "{distractors} {seen_words:?}"
    );
    // The evaluation's seen splits keep distractors from the whole catalogue.
    let split = eval.split("seen_6_8").unwrap();
    let any_unseen = eval.split_tasks(split).enumerate().any(|(k, task)| {
        let s = draw(&eval, split, task, 1000 + k as u64, &placement).unwrap();
        s.labels.iter().skip(1).any(|l| unseen(&l.kind, &l.color))
    });
    assert!(any_unseen);
}
