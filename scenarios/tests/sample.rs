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
