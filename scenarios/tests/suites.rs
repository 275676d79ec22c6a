//! The task suites: they validate, mirror the paper's protocol (15 seen training tasks, 34
//! evaluation tasks in 8 splits), their unseen splits are unseen with respect to training,
//! and every prompt they can produce is in the vocabulary file.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use astra_scenarios::catalogue::{Difficulty, Size};
use astra_scenarios::language::{TEMPLATES, Tokenizer, UNK, vocabulary};
use astra_scenarios::suite::DistractorWords;
use astra_scenarios::{Catalogue, Suite};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn suites() -> (Suite, Suite) {
    (
        Suite::from_file(dir().join("suites/train.toml")).unwrap(),
        Suite::from_file(dir().join("suites/eval.toml")).unwrap(),
    )
}

#[test]
fn every_suite_file_validates() {
    let mut n = 0;
    for entry in std::fs::read_dir(dir().join("suites")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let suite = Suite::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(!suite.splits.is_empty(), "{}", path.display());
            n += 1;
        }
    }
    assert!(n >= 2);
}

/// The built-in suites (embedded in the program) are the files of `suites/`, includes and all,
/// and an unknown name lists the ones there are.
#[test]
fn the_built_in_suites_are_the_suite_files() {
    for (file, _) in astra_scenarios::suite::BUILTIN_SUITES {
        let name = file.trim_end_matches(".toml");
        let built_in = Suite::builtin(name).unwrap_or_else(|e| panic!("{e}"));
        let read = Suite::from_file(dir().join("suites").join(file)).unwrap();
        assert_eq!(built_in.name, read.name);
        assert_eq!(built_in.splits, read.splits, "{file}");
        assert_eq!(built_in.tasks, read.tasks, "{file}");
        assert_eq!(built_in.max_decision_steps, read.max_decision_steps);
        assert_eq!(Suite::builtin(file).unwrap().tasks, read.tasks);
        assert!(
            built_in.source.starts_with("built-in"),
            "{}",
            built_in.source
        );
    }
    let files = std::fs::read_dir(dir().join("suites"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.path().extension().is_some_and(|x| x == "toml"))
        })
        .count();
    assert_eq!(
        files,
        astra_scenarios::suite::BUILTIN_SUITES.len(),
        "a suite file is not built in"
    );
    let e = Suite::builtin("evaluation").unwrap_err().to_string();
    assert!(
        e.contains("\"evaluation\"") && e.contains("train, eval, disturbed"),
        "{e}"
    );
}

#[test]
fn the_suites_follow_the_papers_protocol() {
    let (train, eval) = suites();
    assert_eq!(train.tasks.len(), 15);
    assert!(train.tasks.iter().all(|t| t.group == "seen"));
    assert_eq!(train.split("train").unwrap().distractors, [2, 4]);
    assert_eq!(eval.tasks.len(), 34);
    let names: Vec<&str> = eval.splits.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "seen_0",
            "seen_2_4",
            "seen_6_8",
            "unseen_color",
            "unseen_size",
            "unseen_shape",
            "unseen_container",
            "unseen_all"
        ]
    );
    // The paper's splits neither disturb nor scale.
    for s in &eval.splits {
        assert!(
            s.disturbance.is_none() && s.scale.is_none() && s.stretch.is_none(),
            "{}",
            s.name
        );
    }
    for s in &eval.splits {
        let expect = match s.name.as_str() {
            "seen_0" => [0, 0],
            "seen_6_8" => [6, 8],
            _ => [2, 4],
        };
        assert_eq!(s.distractors, expect, "{}", s.name);
        assert!(eval.split_tasks(s).count() >= 3, "{}", s.name);
    }
    // All three difficulty levels among the seen tasks.
    let levels: HashSet<Difficulty> = train.tasks.iter().map(|t| t.difficulty).collect();
    assert_eq!(levels.len(), 3);
}

/// What each unseen split varies really is absent from training, and nothing else is.
#[test]
fn unseen_splits_are_unseen_in_training() {
    let (train, eval) = suites();
    let objects: HashSet<&str> = train
        .tasks
        .iter()
        .map(|t| t.target.object.as_str())
        .collect();
    let colors: HashSet<&str> = train
        .tasks
        .iter()
        .map(|t| t.target.color.as_str())
        .collect();
    let containers: HashSet<&str> = train
        .tasks
        .iter()
        .map(|t| t.container.object.as_str())
        .collect();
    assert!(train.tasks.iter().all(|t| t.target.size == Size::Regular));
    for t in &eval.tasks {
        let new_object = !objects.contains(t.target.object.as_str());
        let new_color = !colors.contains(t.target.color.as_str());
        let new_size = t.target.size != Size::Regular;
        let new_container = !containers.contains(t.container.object.as_str());
        let got = [new_color, new_size, new_object, new_container];
        let want = match t.group.as_str() {
            "seen" => [false; 4],
            "unseen_color" => [true, false, false, false],
            "unseen_size" => [false, true, false, false],
            "unseen_shape" => [false, false, true, false],
            "unseen_container" => [false, false, false, true],
            "unseen_all" => [true; 4],
            other => panic!("unexpected group {other}"),
        };
        assert_eq!(got, want, "{} (colour, size, shape, container)", t.name);
    }
}

#[test]
fn every_prompt_is_in_the_vocabulary_file() {
    let file = Tokenizer::from_file(dir().join("vocab.txt")).unwrap();
    assert_eq!(
        file,
        vocabulary(&Catalogue::builtin()),
        "scenarios/vocab.txt is stale: regenerate it with \
         `cargo test -p astra-scenarios --test suites -- --ignored write_vocabulary`"
    );
    let (_, eval) = suites();
    for t in &eval.tasks {
        for k in 0..TEMPLATES.len() {
            let p = t.prompt(k);
            let ids = file.encode(&p);
            assert!(!ids.contains(&UNK), "{p}");
            assert_eq!(file.decode(&ids), p);
        }
    }
}

/// Writes `scenarios/vocab.txt` from the built-in catalogue.
#[test]
#[ignore = "writes scenarios/vocab.txt"]
fn write_vocabulary() {
    vocabulary(&Catalogue::builtin())
        .save(dir().join("vocab.txt"))
        .unwrap();
}

#[test]
fn suite_errors_name_the_entry_and_field() {
    let head =
        "[suite]\nname = \"s\"\n[[split]]\nname = \"a\"\ngroup = \"seen\"\ndistractors = [2, 4]\n";
    let task = "[[task]]\nname = \"t\"\ngroup = \"seen\"\ntarget = { object = \"apple\", color = \"red\" }\ncontainer = { object = \"bin\", color = \"blue\" }\n";
    let ok = format!("{head}{task}");
    assert!(Suite::from_toml_str(&ok, "s.toml", None).is_ok());
    let jittered = ok.replace("[2, 4]\n", "[2, 4]\nscale = [0.85, 1.15]\n");
    let s = Suite::from_toml_str(&jittered, "s.toml", None).unwrap();
    assert_eq!(s.splits[0].scale, Some([0.85, 1.15]));
    let named = ok.replace("[2, 4]\n", "[2, 4]\ndistractor_words = \"tasks\"\n");
    let s = Suite::from_toml_str(&named, "s.toml", None).unwrap();
    assert_eq!(s.splits[0].distractor_words, DistractorWords::Tasks);
    // red apple into blue bin: the words red, blue, apple (and the distractor-only mug).
    let words: Vec<String> = s
        .distractor_candidates(&s.splits[0], &s.tasks[0])
        .iter()
        .map(|(o, c)| format!("{c} {}", s.catalogue.objects[*o].name))
        .collect();
    assert_eq!(words, ["red mug", "blue mug"]);
    for (text, needle) in [
        (
            ok.replace("\"apple\"", "\"pear\""),
            "task[0] \"t\": `target.object`: unknown object \"pear\"",
        ),
        (
            ok.replace("color = \"red\"", "color = \"cyan\""),
            "`target.color`: a apple is not \"cyan\"",
        ),
        (
            ok.replace("color = \"red\" }", "color = \"red\", size = \"large\" }"),
            "wider than the hand opens",
        ),
        (
            ok.replace("\"bin\"", "\"crate\""),
            "`container.object`: unknown container \"crate\"",
        ),
        (
            ok.replace("\"apple\", color = \"red\"", "\"mug\", color = \"red\""),
            "a mug is a distractor only",
        ),
        (
            ok.replace("[2, 4]\n", "[2, 4]\ndistractor_words = \"tasks\"\n")
                .replace(
                    "\"apple\", color = \"red\"",
                    "\"banana\", color = \"yellow\"",
                )
                .replace("\"bin\", color = \"blue\"", "\"box\", color = \"gray\""),
            "split[0] \"a\": `distractor_words` = \"tasks\": no object but task \"t\"'s target",
        ),
        (
            ok.replace("[2, 4]\n", "[2, 4]\ndistractor_words = \"named\"\n"),
            "unknown variant `named`",
        ),
        (
            ok.replace("[2, 4]", "[4, 2]"),
            "split[0] \"a\": `distractors` = [4, 2]",
        ),
        (
            ok.replace("[2, 4]\n", "[2, 4]\nscale = [1.2, 0.9]\n"),
            "split[0] \"a\": `scale` = [1.2, 0.9]: need 0.5 <= lo <= hi <= 1.5",
        ),
        (
            ok.replace("[2, 4]\n", "[2, 4]\nscale = [0.1, 0.9]\n"),
            "`scale` = [0.1, 0.9]",
        ),
        (
            ok.replace(
                "[2, 4]\n",
                "[2, 4]\ndisturbance = { kind = \"target\", distance = [0.08, 0.03] }\n",
            ),
            "`disturbance.distance` = [0.08, 0.03]: need 0 <= lo <= hi <= 0.3 (m)",
        ),
        (
            ok.replace(
                "[2, 4]\n",
                "[2, 4]\ndisturbance = { kind = \"grasp\", speed = [0.1, 9.0] }\n",
            ),
            "`disturbance.speed` = [0.1, 9]: need 0 <= lo <= hi <= 2 (m/s)",
        ),
        (
            ok.replace(
                "[2, 4]\n",
                "[2, 4]\ndisturbance = { kind = \"arm\", force = [-1.0, 50.0] }\n",
            ),
            "`disturbance.force` = [-1, 50]: need 0 <= lo <= hi <= 500 (N)",
        ),
        (
            ok.replace(
                "[2, 4]\n",
                "[2, 4]\ndisturbance = { kind = \"earthquake\" }\n",
            ),
            "unknown variant `earthquake`",
        ),
        (
            ok.replace(
                "group = \"seen\"\ndistractors",
                "group = \"unseen\"\ndistractors",
            ),
            "`group`: no task is in group \"unseen\"",
        ),
        (
            format!("{ok}{task}"),
            "task[1] \"t\": `name`: \"t\" is used twice",
        ),
        (
            ok.replace("name = \"s\"", "name = \"s\"\ninclude = [\"nowhere.toml\"]"),
            "s.toml: suite: `include` nowhere.toml: cannot read it",
        ),
        (
            ok.replace(
                "group = \"seen\"\ntarget",
                "group = \"seen\"\ncolour = 1\ntarget",
            ),
            "unknown field `colour`",
        ),
        (
            ok.replace("name = \"s\"", "name = \"s\"\nrolling_resistance = -0.001"),
            "s.toml: suite: `rolling_resistance` = -0.001: must be a finite length >= 0 (m)",
        ),
        (
            ok.replace("name = \"s\"", "name = \"s\"\nrolling_resistance = nan"),
            "`rolling_resistance` = NaN",
        ),
    ] {
        let e = Suite::from_toml_str(&text, "s.toml", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "`{e}` lacks `{needle}`");
    }
}

#[test]
fn for_each_episode_runs_every_episode_and_returns_the_first_error_by_index() {
    use std::sync::Mutex;
    let (_, eval) = suites();
    let split = eval.split("unseen_shape").unwrap();
    let tasks: Vec<String> = eval.split_tasks(split).map(|t| t.name.clone()).collect();
    assert!(tasks.len() > 1);
    // Out of order on purpose: results follow `indices`, not the index order.
    let indices = [7, 2, 9, 0, 5, 11, 3];
    let ran = Mutex::new(Vec::new());
    let each = |i: usize, task: &astra_scenarios::Task, seed: u64| {
        ran.lock().unwrap().push(i);
        assert_eq!(task.name, tasks[i % tasks.len()], "episode {i}'s task");
        assert_eq!(seed, 1000 + i as u64, "episode {i}'s seed");
        // Episodes 9 and 5 fail; 9 comes first in `indices`.
        if i == 9 || i == 5 {
            Err(format!("episode {i} failed"))
        } else {
            Ok(i * 10)
        }
    };
    let seed_of = |i: usize| 1000 + i as u64;
    let r = astra_scenarios::eval::for_each_episode(&eval, split, &indices, &seed_of, &each);
    assert_eq!(r, Err("episode 9 failed".to_string()));
    let mut all = ran.into_inner().unwrap();
    all.sort_unstable();
    assert_eq!(
        all,
        vec![0, 2, 3, 5, 7, 9, 11],
        "every episode ran despite the failures"
    );
    let ok = |i: usize, _: &astra_scenarios::Task, _: u64| Ok::<_, String>(i * 10);
    let r = astra_scenarios::eval::for_each_episode(&eval, split, &indices, &seed_of, &ok);
    assert_eq!(r, Ok(indices.iter().map(|i| i * 10).collect::<Vec<_>>()));
}

/// A suite's `rolling_resistance` reaches the simulator of its episodes and its hash; without
/// it, episodes run at the simulator's default and the hash is the one results carried before
/// the setting existed.
#[test]
fn a_suites_rolling_resistance_reaches_its_episodes_and_its_hash() {
    use astra_scenarios::episode::{Episode, EpisodeParams};
    use astra_scenarios::report::suite_hash;
    use astra_scenarios::sample::{Placement, draw};
    let text = std::fs::read_to_string(dir().join("suites/train.toml")).unwrap();
    let plain = Suite::from_toml_str(&text, "train.toml", None).unwrap();
    let set = Suite::from_toml_str(
        &text.replacen(
            "[suite]\nname = \"train\"",
            "[suite]\nname = \"train\"\nrolling_resistance = 0.0004",
            1,
        ),
        "train.toml",
        None,
    )
    .unwrap();
    assert_eq!(plain.rolling_resistance, None);
    assert_eq!(set.rolling_resistance, Some(0.0004));
    assert_ne!(suite_hash(&plain), suite_hash(&set));
    // The evaluation suite's hash as the results of the suite file itself carry it, those
    // written before the setting existed too (scenarios/results/validation/astra-round14-val11.json).
    let (_, eval) = suites();
    assert_eq!(suite_hash(&eval), "c2afbf746212809b");
    let panda = astra_robots::panda();
    let default = astra_physics::SimOptions::default().rolling_resistance;
    for (suite, b) in [(&plain, default), (&set, 0.0004)] {
        let params = EpisodeParams::of(suite);
        assert_eq!(params.sim.rolling_resistance, b);
        let split = &suite.splits[0];
        let task = &suite.tasks[0];
        let setup = draw(suite, split, task, 7, &Placement::default()).unwrap();
        let interior = suite
            .catalogue
            .container(&task.container.object)
            .unwrap()
            .interior();
        let episode = Episode::new(&panda, setup, interior, &params).unwrap();
        assert_eq!(episode.sim().rolling_resistance(), b);
    }
}

/// `raise_grasps = true` reaches the episodes' parameters, what result files record of them
/// and the suite's hash; off by default, where both are as before the setting existed.
#[test]
fn a_suites_raise_grasps_reaches_its_episodes_and_its_hash() {
    use astra_scenarios::episode::EpisodeParams;
    use astra_scenarios::report::suite_hash;
    let text = std::fs::read_to_string(dir().join("suites/train.toml")).unwrap();
    let plain = Suite::from_toml_str(&text, "train.toml", None).unwrap();
    let set = Suite::from_toml_str(
        &text.replacen(
            "[suite]\nname = \"train\"",
            "[suite]\nname = \"train\"\nraise_grasps = true",
            1,
        ),
        "train.toml",
        None,
    )
    .unwrap();
    assert!(!plain.raise_grasps && set.raise_grasps);
    assert!(!EpisodeParams::of(&plain).raise_grasps && EpisodeParams::of(&set).raise_grasps);
    assert_ne!(suite_hash(&plain), suite_hash(&set));
    assert_eq!(
        EpisodeParams::of(&plain).simulator(),
        "rolling_resistance=0.001 robot_without_margin=true"
    );
    assert_eq!(
        EpisodeParams::of(&set).simulator(),
        "rolling_resistance=0.001 robot_without_margin=true raise_grasps=true"
    );
    let bad = text.replacen(
        "[suite]\nname = \"train\"",
        "[suite]\nname = \"train\"\nraise_grasps = 1",
        1,
    );
    let e = Suite::from_toml_str(&bad, "train.toml", None)
        .unwrap_err()
        .to_string();
    // The line of `raise_grasps = 1`, the column of its value.
    assert!(
        e.contains("train.toml: top level, line 6, column 16: invalid type: integer `1`, expected a boolean"),
        "{e}"
    );
}

/// `collision_model = "meshes"` gives the suite's episodes the mesh model (its robot's links
/// are rounded hulls) and the suite another hash; capsules by default, where the hash is as
/// before the setting existed; an unknown model is an error naming the line.
#[test]
fn a_suites_collision_model_reaches_its_robot_and_its_hash() {
    use astra_scenarios::CollisionModel;
    use astra_scenarios::report::suite_hash;
    let text = std::fs::read_to_string(dir().join("suites/train.toml")).unwrap();
    let with = |line: &str| {
        text.replacen(
            "[suite]\nname = \"train\"",
            &format!("[suite]\nname = \"train\"\n{line}"),
            1,
        )
    };
    let plain = Suite::from_toml_str(&text, "train.toml", None).unwrap();
    let capsules =
        Suite::from_toml_str(&with("collision_model = \"capsules\""), "train.toml", None).unwrap();
    let meshes =
        Suite::from_toml_str(&with("collision_model = \"meshes\""), "train.toml", None).unwrap();
    assert_eq!(plain.collision_model, CollisionModel::Capsules);
    assert_eq!(meshes.collision_model, CollisionModel::Meshes);
    assert_eq!(suite_hash(&plain), suite_hash(&capsules));
    assert_ne!(suite_hash(&plain), suite_hash(&meshes));
    let kinds = |s: &Suite| {
        s.robot()
            .collision_shapes()
            .iter()
            .filter(|c| c.geometry.kind() == "rounded_mesh")
            .count()
    };
    assert_eq!((kinds(&plain), kinds(&meshes)), (0, 9));
    let e = Suite::from_toml_str(&with("collision_model = \"cubes\""), "train.toml", None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("train.toml: top level, line 6") && e.contains("unknown variant `cubes`"),
        "{e}"
    );
}
