//! Training: the tiny model fits a small synthetic set, the loss falls, checkpoints round-trip
//! and reject bad files, a resumed run continues exactly, the schedule and clipping hold.

use std::ops::ControlFlow;
use std::path::PathBuf;

use astra_policy::batch::{Batch, Trajectory};
use astra_policy::checkpoint;
use astra_policy::data::{Dataset, synthetic};
use astra_policy::train::{clip_global_norm, evaluate, learning_rate, split, train};
use astra_policy::{Astra, Config, PolicyError, Vocabulary, configs, device};
use burn::optim::GradientsParams;

mod common;
use common::unit_bins;

fn tiny() -> Config {
    Config::from_toml(configs::TINY, "tiny.toml").expect("tiny config")
}

/// The vocabulary of synthetic trajectories for `c`'s word table.
fn syn(c: &Config) -> Vocabulary {
    Vocabulary::synthetic(c.model.vocab_size)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("astra-policy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn logits(model: &Astra, data: &[Trajectory]) -> Vec<f32> {
    let refs: Vec<&Trajectory> = data.iter().collect();
    let batch = Batch::new(&refs, model.config()).unwrap();
    let out = model.forward(&batch, true);
    out.logits
        .into_iter()
        .flat_map(|l| {
            l.into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap()
        })
        .collect()
}

#[test]
fn tiny_model_overfits_a_small_synthetic_set() {
    let mut cfg = tiny();
    cfg.train.validation_fraction = 0.0;
    cfg.train.epochs = 300;
    cfg.train.batch_size = 4;
    let data = synthetic(&cfg.model, 8, 4, 11);
    let out = tmp("overfit");
    let report = train(&cfg, &data, &syn(&cfg), &out, false, |_| {
        ControlFlow::Continue(())
    })
    .unwrap();
    let first = report.epochs.first().unwrap().train_loss;
    let last = report.epochs.last().unwrap().train_loss;
    assert!(last < 0.05 * first, "loss {first} -> {last}");
    let (model, _) = checkpoint::load(&out.join("last"), &device()).unwrap();
    let refs: Vec<&Trajectory> = data.iter().collect();
    let (_, acc) = evaluate(&model, &refs, 8);
    assert_eq!(
        acc.rates(),
        vec![1.0; cfg.model.action_dims()],
        "accuracy {:?}",
        acc.rates()
    );
    for f in [
        "metrics.jsonl",
        "curves.png",
        "last/model.safetensors",
        "last/config.json",
        "best/model.safetensors",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let lines = std::fs::read_to_string(out.join("metrics.jsonl")).unwrap();
    assert_eq!(
        lines
            .lines()
            .filter(|l| l.contains("\"kind\":\"epoch\""))
            .count(),
        300
    );
}

#[test]
fn a_resumed_run_continues_exactly() {
    let mut cfg = tiny();
    cfg.train.epochs = 4;
    cfg.train.cdl_alpha = 0.2;
    // With dropout, so that the resumed epochs must draw the same masks.
    cfg.model.dropout = 0.1;
    let data = synthetic(&cfg.model, 10, 3, 12);
    let whole = tmp("whole");
    let r = train(&cfg, &data, &syn(&cfg), &whole, false, |_| {
        ControlFlow::Continue(())
    })
    .unwrap();
    assert!(!r.interrupted);
    let steps_per_epoch = 9usize.div_ceil(cfg.train.batch_size);
    // Interrupt in the middle of the third epoch: the checkpoint holds two epochs.
    let parts = tmp("parts");
    let r = train(&cfg, &data, &syn(&cfg), &parts, false, |p| {
        if p.step == 2 * steps_per_epoch + 1 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })
    .unwrap();
    assert!(r.interrupted);
    assert_eq!(r.epochs.len(), 2);
    let r = train(&cfg, &data, &syn(&cfg), &parts, true, |_| {
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!(
        r.epochs.iter().map(|e| e.epoch).collect::<Vec<_>>(),
        vec![2, 3]
    );
    let a = checkpoint::load(&whole.join("last"), &device()).unwrap().0;
    let b = checkpoint::load(&parts.join("last"), &device()).unwrap().0;
    let (la, lb) = (logits(&a, &data), logits(&b, &data));
    let diff = la
        .iter()
        .zip(&lb)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    assert_eq!(diff, 0.0, "resumed run differs by {diff}");
    let metrics = |d: &PathBuf| {
        std::fs::read_to_string(d.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .count()
    };
    assert_eq!(metrics(&whole), metrics(&parts));
    // A different configuration cannot resume this run.
    let mut other = cfg.clone();
    other.model.width = 48;
    assert!(matches!(
        train(&other, &data, &syn(&other), &parts, true, |_| {
            ControlFlow::Continue(())
        }),
        Err(PolicyError::Checkpoint(_))
    ));
}

/// The same weights give the same file: eight saves (each writes its metadata through a
/// fresh `HashMap`, whose order is drawn per map) are byte-identical, in full and half
/// precision.
#[test]
fn the_same_weights_give_the_same_file() {
    let cfg = tiny();
    let model = Astra::seeded(&cfg.model, 21, &device()).unwrap();
    for f16 in [false, true] {
        let files: Vec<Vec<u8>> = (0..8)
            .map(|i| {
                let dir = tmp(&format!("same-file-{f16}-{i}"));
                if f16 {
                    checkpoint::save_f16(&model, &cfg, &syn(&cfg), &dir).unwrap();
                } else {
                    checkpoint::save(&model, &cfg, &syn(&cfg), &dir).unwrap();
                }
                std::fs::read(dir.join("model.safetensors")).unwrap()
            })
            .collect();
        assert!(
            files.iter().all(|f| f == &files[0]),
            "f16 {f16}: saves differ"
        );
        checkpoint::load(&tmp_dir_of(&format!("same-file-{f16}-0")), &device()).unwrap();
    }
}

/// The folder `tmp(name)` made, without emptying it.
fn tmp_dir_of(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("astra-policy-{name}-{}", std::process::id()))
}

#[test]
fn checkpoints_round_trip_and_reject_bad_files() {
    let cfg = tiny();
    let dev = device();
    let model = Astra::seeded(&cfg.model, 21, &dev).unwrap();
    let data = synthetic(&cfg.model, 3, 3, 22);
    let dir = tmp("ckpt");
    checkpoint::save(&model, &cfg, &syn(&cfg), &dir).unwrap();
    let (back, back_cfg) = checkpoint::load(&dir, &dev).unwrap();
    assert_eq!(back_cfg, cfg);
    assert!(
        logits(&model, &data) == logits(&back, &data),
        "round trip changed outputs"
    );

    // Wrong shapes: a checkpoint of a wider model.
    let mut wide = cfg.clone();
    wide.model.width = 48;
    let other = Astra::seeded(&wide.model, 1, &dev).unwrap();
    let wrong = tmp("ckpt-wrong");
    checkpoint::save(&other, &wide, &syn(&wide), &wrong).unwrap();
    let err = checkpoint::load_weights(Astra::new(&cfg.model, &dev).unwrap(), &wrong).unwrap_err();
    assert!(
        matches!(&err, PolicyError::Checkpoint(m) if m.contains("shape")),
        "{err}"
    );
    // The same weights in a folder whose config.json is the narrower model's: the error names
    // both files, the weights and the configuration that gives the other shape.
    std::fs::write(
        wrong.join(checkpoint::CONFIG),
        serde_json::to_string(&cfg).unwrap(),
    )
    .unwrap();
    let err = checkpoint::load(&wrong, &dev).unwrap_err().to_string();
    let (w, c) = (
        wrong.join(checkpoint::WEIGHTS).display().to_string(),
        wrong.join(checkpoint::CONFIG).display().to_string(),
    );
    assert!(
        err.contains(&format!("{w}: tensor "))
            && err.contains(&format!(
                "has shape [64, 48], the configuration {c} gives [64, 32]"
            )),
        "{err}"
    );

    // Truncated file.
    let bytes = std::fs::read(dir.join(checkpoint::WEIGHTS)).unwrap();
    std::fs::write(dir.join(checkpoint::WEIGHTS), &bytes[..bytes.len() / 2]).unwrap();
    let err = checkpoint::load(&dir, &dev).unwrap_err();
    assert!(
        matches!(&err, PolicyError::Checkpoint(m) if m.contains("safetensors")),
        "{err}"
    );

    // A header that claims more bytes than the file has (a length prefix of 2^60, then an
    // offset past the end), refused by name, nothing of that size reserved.
    // (The weights alone: `load` refuses files this small before reading them, below.)
    let fresh = || Astra::new(&cfg.model, &dev).unwrap();
    let mut huge = (1u64 << 60).to_le_bytes().to_vec();
    huge.extend_from_slice(b"{}");
    std::fs::write(dir.join(checkpoint::WEIGHTS), &huge).unwrap();
    let err = checkpoint::load_weights(fresh(), &dir).unwrap_err();
    assert!(
        matches!(&err, PolicyError::Checkpoint(m) if m.contains("safetensors")),
        "{err}"
    );
    let header = br#"{"word.weight":{"dtype":"F32","shape":[64,32],"data_offsets":[0,8192]}}"#;
    let mut past = (header.len() as u64).to_le_bytes().to_vec();
    past.extend_from_slice(header);
    past.extend_from_slice(&[0u8; 16]);
    std::fs::write(dir.join(checkpoint::WEIGHTS), &past).unwrap();
    let err = checkpoint::load_weights(fresh(), &dir).unwrap_err();
    assert!(
        matches!(&err, PolicyError::Checkpoint(m) if m.contains("safetensors")),
        "{err}"
    );
    // A configuration that describes a model far larger than its weights file (a damaged
    // config.json: the fuzzer's 51 TB request) is refused before the model is built.
    checkpoint::save(&model, &cfg, &syn(&cfg), &dir).unwrap();
    let mut big = cfg.clone();
    big.model.width = 4096;
    big.model.heads = 4;
    big.model.layers = 64;
    big.validate().expect("a valid, large configuration");
    std::fs::write(
        dir.join(checkpoint::CONFIG),
        serde_json::to_string(&big).unwrap(),
    )
    .unwrap();
    let err = checkpoint::load(&dir, &dev).unwrap_err();
    assert!(
        matches!(&err, PolicyError::Checkpoint(m) if m.contains("at least")
            && m.contains("model.safetensors") && m.contains("config.json")),
        "{err}"
    );
    // Sizes no machine trains are configuration errors.
    big.model.width = 1 << 20;
    let err = big.validate().unwrap_err().to_string();
    assert!(err.contains("width") && err.contains("more than"), "{err}");

    // Garbage config.
    std::fs::write(dir.join(checkpoint::CONFIG), "{\"model\": 3}").unwrap();
    assert!(matches!(
        checkpoint::load(&dir, &dev),
        Err(PolicyError::Config(_))
    ));

    // Missing folder.
    assert!(matches!(
        checkpoint::load(&dir.join("nope"), &dev),
        Err(PolicyError::Checkpoint(_))
    ));
}

#[test]
fn same_seed_same_model() {
    let cfg = tiny();
    let data = synthetic(&cfg.model, 2, 3, 1);
    let a = Astra::seeded(&cfg.model, 4, &device()).unwrap();
    let b = Astra::seeded(&cfg.model, 4, &device()).unwrap();
    let c = Astra::seeded(&cfg.model, 5, &device()).unwrap();
    assert!(
        logits(&a, &data) == logits(&b, &data),
        "same seed, different models"
    );
    assert!(
        logits(&a, &data) != logits(&c, &data),
        "different seeds, same model"
    );
}

#[test]
fn schedule_warms_up_then_decays_to_the_floor() {
    let mut c = tiny().train;
    c.learning_rate = 1e-3;
    c.min_learning_rate = 1e-5;
    c.warmup_steps = 10;
    let lr: Vec<f64> = (0..=110).map(|s| learning_rate(s, 110, &c)).collect();
    assert!((lr[9] - 1e-3).abs() < 1e-12);
    assert!(lr[..10].windows(2).all(|w| w[1] > w[0]));
    assert!(lr[10..].windows(2).all(|w| w[1] <= w[0] + 1e-15));
    assert!((lr[110] - 1e-5).abs() < 1e-12);
    assert!((lr[60] - (1e-5 + 0.5 * (1e-3 - 1e-5))).abs() < 1e-9);
}

#[test]
fn clipping_bounds_the_global_norm() {
    let cfg = tiny();
    let dev = device().autodiff();
    let model = Astra::seeded(&cfg.model, 2, &dev).unwrap();
    let data = synthetic(&cfg.model, 4, 3, 3);
    let refs: Vec<&Trajectory> = data.iter().collect();
    let batch = Batch::new(&refs, &cfg.model).unwrap();
    let out = model.forward(&batch, true);
    let (loss, _) = astra_policy::loss::behaviour_cloning(&out, &batch);
    let mut grads = GradientsParams::from_grads(loss.backward(), &model);
    let before = clip_global_norm(&model, &mut grads, 0.01);
    assert!(before > 0.01, "norm {before}");
    let after = clip_global_norm(&model, &mut grads, 0.0);
    assert!((after - 0.01).abs() < 1e-4, "clipped norm {after}");
}

#[test]
fn split_is_seeded_and_disjoint() {
    let (a, b) = split(50, 0.1, 3);
    assert_eq!((a.len(), b.len()), (45, 5));
    assert_eq!(split(50, 0.1, 3), (a.clone(), b.clone()));
    assert!(b.iter().all(|i| !a.contains(i)));
    assert_ne!(split(50, 0.1, 4).1, b);
}

#[test]
fn dataset_loader_reads_the_demo_format_and_names_bad_files() {
    let cfg = tiny();
    let c = &cfg.model;
    let dir = tmp("dataset");
    std::fs::create_dir_all(dir.join("episodes")).unwrap();
    // A header as `astra generate` writes it (before labelled data: no actor, labels, ...).
    let meta = serde_json::json!({
        "format": "astra-demos-v1",
        "suite": "s", "split": "train", "seed": 0, "episodes": 1, "grasp_noise_m": 0.01,
        "object_features": vec!["f"; c.object_features],
        "proprio_features": vec!["p"; c.proprio_features],
        "action_space": {"lo": [0.2, -0.5, 0.0], "hi": [0.8, 0.5, 0.5],
            "position_bins": [10, 10, 5], "rotation_bins": 8, "bins": c.action_bins},
        "vocab": "vocab.txt",
    });
    std::fs::write(dir.join("dataset.json"), meta.to_string()).unwrap();
    std::fs::write(dir.join("vocab.txt"), "<pad>\n<unk>\npick\nred\n").unwrap();
    let obj = |id: f64| {
        let mut v = vec![0.0; c.object_features];
        v[0] = id;
        v
    };
    let ep = serde_json::json!({
        "index": 0, "task": "t", "split": "train", "seed": 5, "prompt": "pick red",
        "success": true, "prompt_tokens": [1, 2], "grasp_attempts": 1, "regrasps": 0,
        "steps": [
            {"objects": [obj(1.0), obj(2.0), obj(3.0)], "proprio": vec![0.5; c.proprio_features], "action": [1, 2, 3, 4, 5, 6, 1], "outcome": "reached"},
            {"objects": [obj(1.0), obj(2.0), obj(3.0)], "proprio": vec![0.5; c.proprio_features], "action": [], "outcome": "reached"},
        ],
    });
    std::fs::write(dir.join("episodes/000000.json"), ep.to_string()).unwrap();
    let ds = Dataset::load(&dir, c, 0).unwrap();
    assert_eq!(ds.trajectories.len(), 1);
    assert_eq!(ds.vocab.words(), &["<pad>", "<unk>", "pick", "red"]);
    let t = &ds.trajectories[0];
    assert_eq!(t.prompt, vec![1, 2]);
    assert_eq!(t.steps.len(), 1, "a step without an action is left out");
    let mut ids: Vec<f32> = t.steps[0].objects.iter().map(|o| o[0]).collect();
    ids.sort_by(f32::total_cmp);
    assert_eq!(ids, vec![1.0, 2.0, 3.0]);

    // A dataset without a vocabulary, or with one that does not start with <pad> and
    // <unk>, or lists a word twice, is refused, naming the file.
    for (text, says) in [
        (None, "vocab.txt"),
        (Some("pick\nred\n"), "<pad> and <unk>"),
        (
            Some("<pad>\n<unk>\nred\nred\n"),
            "line 4: `red` is listed twice",
        ),
        (Some("<pad>\n<unk>\nred\n\npick\n"), "line 4: empty line"),
        (
            Some("<pad>\n<unk>\nRed\n"),
            "line 3: `Red` is not one normalised word",
        ),
    ] {
        match text {
            Some(t) => std::fs::write(dir.join("vocab.txt"), t).unwrap(),
            None => std::fs::remove_file(dir.join("vocab.txt")).unwrap(),
        }
        let err = Dataset::load(&dir, c, 0).unwrap_err().to_string();
        assert!(err.contains("vocab.txt") && err.contains(says), "{err}");
    }
    std::fs::write(dir.join("vocab.txt"), "<pad>\n<unk>\npick\nred\n").unwrap();

    // A bin out of range names the file and step.
    let bad = ep.to_string().replace("[1,2,3,4,5,6,1]", "[1,2,3,4,5,6,7]");
    std::fs::write(dir.join("episodes/000001.json"), bad).unwrap();
    let err = Dataset::load(&dir, c, 0).unwrap_err().to_string();
    assert!(
        err.contains("000001.json") && err.contains("step 0"),
        "{err}"
    );
    std::fs::write(dir.join("episodes/000001.json"), "{ not json").unwrap();
    let err = Dataset::load(&dir, c, 0).unwrap_err().to_string();
    assert!(err.contains("000001.json"), "{err}");
    std::fs::remove_file(dir.join("episodes/000001.json")).unwrap();

    // A dataset for other bins.
    let mut m2 = c.clone();
    m2.action_bins[0] = 11;
    let err = Dataset::load(&dir, &m2, 0).unwrap_err().to_string();
    assert!(
        err.contains("dataset.json") && err.contains("bins"),
        "{err}"
    );

    // v2: labels are the targets, the executed actions stay the history; a labelled episode
    // is marked as such; a label out of range names the step.
    let mut meta2 = meta.clone();
    meta2["format"] = "astra-demos-v2".into();
    std::fs::write(dir.join("dataset.json"), meta2.to_string()).unwrap();
    let mut labelled = ep.clone();
    labelled["success"] = false.into();
    labelled["steps"][0]["label"] = serde_json::json!([2, 2, 3, 4, 5, 6, 0]);
    labelled["steps"][0]["actor"] = "expert".into();
    std::fs::write(dir.join("episodes/000000.json"), labelled.to_string()).unwrap();
    let ds = Dataset::load(&dir, c, 0).unwrap();
    assert_eq!(ds.labelled, vec![true]);
    let s0 = &ds.trajectories[0].steps[0];
    assert_eq!(s0.action, vec![1, 2, 3, 4, 5, 6, 1]);
    assert_eq!(s0.target(), &[2, 2, 3, 4, 5, 6, 0]);
    labelled["steps"][0]["label"] = serde_json::json!([2, 2, 3, 4, 5, 6, 9]);
    std::fs::write(dir.join("episodes/000000.json"), labelled.to_string()).unwrap();
    let err = Dataset::load(&dir, c, 0).unwrap_err().to_string();
    assert!(err.contains("step 0 label"), "{err}");

    // Another format version is refused, naming it.
    meta2["format"] = "astra-demos-v9".into();
    std::fs::write(dir.join("dataset.json"), meta2.to_string()).unwrap();
    let err = Dataset::load(&dir, c, 0).unwrap_err().to_string();
    assert!(
        err.contains("astra-demos-v9") && err.contains("dataset.json"),
        "{err}"
    );
}

/// A trajectory of `steps` steps over `objects` (kind, colour) with the prompt `prompt`;
/// numeric feature 0 (overall feature 3) tags each object with its index + 1.
fn scene(prompt: &[u32], objects: &[(u32, u32)], steps: usize) -> Trajectory {
    let c = tiny().model;
    let step = |t: usize| astra_policy::Step {
        objects: objects
            .iter()
            .enumerate()
            .map(|(i, &(kind, colour))| {
                let mut f = vec![0f32; c.object_features];
                f[0] = kind as f32;
                f[1] = colour as f32;
                f[3] = (i + 1) as f32;
                f[4] = 0.3 + 0.01 * t as f32;
                f
            })
            .collect(),
        proprio: vec![0.0; c.proprio_features],
        action: vec![0; c.action_dims()],
        label: None,
    };
    Trajectory {
        prompt: prompt.to_vec(),
        steps: (0..steps).map(step).collect(),
    }
}

fn augmented_config(permute: Vec<usize>, p: f64, reshuffle: bool) -> Config {
    let mut c = tiny();
    c.train.permute_words = permute;
    c.train.permute_probability = p;
    c.train.reshuffle_objects = reshuffle;
    c.validate().expect("valid augmentation");
    c
}

#[test]
fn word_permutation_keeps_which_object_the_prompt_names() {
    use astra_policy::augment::Augment;
    use rand::SeedableRng;
    // Kinds 20, 21; colours 30..=34 in the training data; 40 is an unseen colour (only in the
    // held-out trajectory); 9 a filler word. The prompt "20 30 9" names object 1 (kind 20,
    // colour 30) among a same-kind distractor (colour 31) and a same-colour one (kind 21).
    let c = augmented_config(vec![1], 1.0, false);
    let anchor = scene(&[20, 30, 9], &[(20, 30), (20, 31), (21, 30), (21, 32)], 3);
    let others = [
        scene(&[21, 33, 9], &[(21, 33), (20, 34)], 2),
        scene(&[20, 34, 9], &[(20, 34), (20, 32)], 2),
    ];
    let held_out = scene(&[20, 40, 9], &[(20, 40), (21, 30)], 2);
    let aug = Augment::new(&c.model, &c.train, others.iter().chain([&anchor]));
    assert_eq!(aug.words(1), &[30, 31, 32, 33, 34]);
    assert!(
        aug.words(0).is_empty(),
        "kinds are not permuted unless asked"
    );
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut changed = 0;
    for _ in 0..40 {
        let t = aug.apply(&anchor, &mut rng);
        assert_eq!(t.prompt[0], 20, "the kind word stays");
        assert_eq!(t.prompt[2], 9, "a word that is no colour stays");
        assert!(aug.words(1).contains(&t.prompt[1]), "only training colours");
        changed += usize::from(t.prompt[1] != 30);
        for s in &t.steps {
            let named: Vec<f32> = s
                .objects
                .iter()
                .filter(|o| o[0] as u32 == t.prompt[0] && o[1] as u32 == t.prompt[1])
                .map(|o| o[3])
                .collect();
            assert_eq!(named, vec![1.0], "the prompt still names object 1, only it");
            // One permutation for all: objects 1 and 3 share a colour, 1 and 2, 1 and 4 do not.
            assert_eq!(s.objects[0][1], s.objects[2][1]);
            assert_ne!(s.objects[0][1], s.objects[1][1]);
            assert_ne!(s.objects[0][1], s.objects[3][1]);
        }
        for (s, orig) in t.steps.iter().zip(&anchor.steps) {
            for (o, p) in s.objects.iter().zip(&orig.objects) {
                let rest = |x: &Vec<f32>| [&x[..1], &x[2..]].concat();
                assert_eq!(rest(o), rest(p), "only the colour feature changes");
            }
        }
        assert_eq!(t.steps.len(), anchor.steps.len());
        assert!(
            t.steps
                .iter()
                .zip(&anchor.steps)
                .all(|(a, b)| a.action == b.action)
        );
    }
    assert!(
        changed >= 25,
        "colours were permuted in {changed} of 40 draws"
    );
    // An unseen colour is never introduced, nor moved.
    for _ in 0..20 {
        let t = aug.apply(&held_out, &mut rng);
        assert_eq!(t.prompt[1], 40);
        assert_eq!(t.steps[0].objects[0][1], 40.0);
    }
    // Probability 0: nothing changes.
    let none = augmented_config(vec![1], 0.0, false);
    let aug0 = Augment::new(&none.model, &none.train, others.iter().chain([&anchor]));
    assert!(!aug0.is_active());
    assert_eq!(aug0.apply(&anchor, &mut rng), anchor);
}

#[test]
fn a_word_that_is_also_another_feature_is_not_permuted() {
    use astra_policy::augment::Augment;
    // 25 is a colour and a kind ("orange"): permuting it as a colour would rename a kind.
    let c = augmented_config(vec![1], 1.0, false);
    let data = [
        scene(&[20, 25], &[(20, 25), (25, 31)], 1),
        scene(&[21, 31], &[(21, 31), (20, 32)], 1),
    ];
    let aug = Augment::new(&c.model, &c.train, data.iter());
    assert_eq!(aug.words(1), &[31, 32]);
}

#[test]
fn reshuffled_objects_keep_their_identity_across_steps() {
    use astra_policy::augment::Augment;
    use rand::SeedableRng;
    let c = augmented_config(Vec::new(), 0.5, true);
    let t = scene(
        &[20, 30],
        &[(20, 30), (20, 31), (21, 30), (21, 32), (21, 33)],
        4,
    );
    let aug = Augment::new(&c.model, &c.train, [&t]);
    assert!(aug.is_active());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut orders = std::collections::BTreeSet::new();
    for _ in 0..30 {
        let a = aug.apply(&t, &mut rng);
        assert_eq!(a.prompt, t.prompt);
        let order: Vec<u32> = a.steps[0].objects.iter().map(|o| o[3] as u32).collect();
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, vec![1, 2, 3, 4, 5], "the same objects");
        for (s, orig) in a.steps.iter().zip(&t.steps) {
            for (o, &k) in s.objects.iter().zip(&order) {
                assert_eq!(o, &orig.objects[k as usize - 1], "object {k} moved whole");
            }
        }
        orders.insert(order);
    }
    assert!(
        orders.len() >= 10,
        "{} distinct orders in 30 draws",
        orders.len()
    );
}

#[test]
fn bad_augmentation_settings_are_named() {
    let mut c = tiny();
    c.train.permute_words = vec![3];
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("permute_words") && e.contains('3'), "{e}");
    let mut c = tiny();
    c.train.permute_probability = 1.5;
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("permute_probability"), "{e}");
    let text = format!(
        "{}\npermute_words = [1]\nreshuffle_objects = true\n",
        configs::TINY
    );
    let c = Config::from_toml(&text, "t.toml").expect("parses");
    assert_eq!(c.train.permute_words, vec![1]);
    assert!(c.train.reshuffle_objects);
    assert_eq!(c.train.permute_probability, 0.5);
}

fn fresh_config(p: f64, unnamed: bool) -> Config {
    let mut c = tiny();
    c.train.fresh_words = vec![0, 1];
    c.train.fresh_probability = p;
    c.train.fresh_unnamed = unnamed;
    c.validate().expect("valid augmentation");
    c
}

#[test]
fn fresh_words_stand_for_a_named_word_everywhere_and_unnamed_words_are_always_fresh() {
    use astra_policy::augment::Augment;
    use rand::SeedableRng;
    // Kinds 20, 21 and colours 30, 33 are named by training prompts; kind 22 and colours
    // 31, 32, 34, 35 occur only on distractors. The anchor "20 30 9" names object 1.
    let anchor = scene(&[20, 30, 9], &[(20, 30), (20, 31), (21, 30), (22, 35)], 3);
    let other = scene(&[21, 33, 9], &[(21, 33), (20, 34), (21, 32)], 2);
    let data = [anchor.clone(), other.clone()];
    let c = fresh_config(1.0, true);
    let (vocab, w) = (c.model.vocab_size as u32, c.model.width);
    let aug = Augment::new(&c.model, &c.train, data.iter());
    assert!(aug.draws_fresh());
    assert_eq!(
        aug.unnamed().iter().copied().collect::<Vec<_>>(),
        vec![22, 31, 32, 34, 35]
    );
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let (out, fresh) = aug.apply_batch(&[&anchor, &other], &c.model, &mut rng);
    let (a, o) = (&out[0], &out[1]);
    // Every named word at a fresh feature is fresh (probability 1); the filler is not.
    assert!(a.prompt[0] >= vocab && a.prompt[1] >= vocab && a.prompt[0] != a.prompt[1]);
    assert_eq!(a.prompt[2], 9);
    let mut ids = std::collections::BTreeSet::new();
    for (t, orig) in out.iter().zip([&anchor, &other]) {
        for (s, so) in t.steps.iter().zip(&orig.steps) {
            for (obj, was) in s.objects.iter().zip(&so.objects) {
                for f in 0..2 {
                    let (v, w0) = (obj[f] as u32, was[f] as u32);
                    let fresh_expected = orig.prompt.contains(&w0) || aug.unnamed().contains(&w0);
                    assert_eq!(
                        v >= vocab,
                        fresh_expected,
                        "word {w0} at feature {f} became {v}"
                    );
                    if v >= vocab {
                        ids.insert(v);
                    }
                }
            }
        }
        ids.extend(t.prompt.iter().copied().filter(|&v| v >= vocab));
    }
    // A word the trajectory's prompt does not name and that some prompt names stays a row.
    assert_eq!(a.steps[0].objects[2][0], 21.0);
    assert_eq!(o.steps[0].objects[1][0], 20.0);
    // The fresh ids are vocab..vocab + rows, one vector each of the initialisation's scale.
    let rows = fresh.len() / w;
    assert_eq!(fresh.len(), rows * w);
    assert_eq!(ids, (vocab..vocab + rows as u32).collect());
    // anchor: 20, 30, 31, 22, 35; other: 21, 33, 34, 32.
    assert_eq!(rows, 9);
    let var = fresh.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / fresh.len() as f64;
    assert!((0.015..0.025).contains(&var.sqrt()), "std {}", var.sqrt());
    for s in &a.steps {
        // The prompt still names object 1 and only it; object 3 shares its colour.
        let named: Vec<f32> = s
            .objects
            .iter()
            .filter(|x| x[0] as u32 == a.prompt[0] && x[1] as u32 == a.prompt[1])
            .map(|x| x[3])
            .collect();
        assert_eq!(named, vec![1.0]);
        assert_eq!(s.objects[2][1], s.objects[0][1]);
        assert_eq!(s.objects[1][0], s.objects[0][0]);
        // The same fresh word at every step.
        assert_eq!(
            s.objects,
            a.steps[0]
                .objects
                .iter()
                .zip(&s.objects)
                .map(|(f, x)| {
                    let mut y = x.clone();
                    y[..2].copy_from_slice(&f[..2]);
                    y
                })
                .collect::<Vec<_>>()
        );
    }
    // Two trajectories never share a fresh word, even for the same word.
    let words = |t: &Trajectory| -> std::collections::BTreeSet<u32> {
        t.steps[0]
            .objects
            .iter()
            .flat_map(|x| [x[0] as u32, x[1] as u32])
            .collect()
    };
    assert!(words(a).is_disjoint(&words(o)));
    // Only the id words change.
    for (t, orig) in out.iter().zip([&anchor, &other]) {
        for (s, so) in t.steps.iter().zip(&orig.steps) {
            assert_eq!(s.action, so.action);
            for (x, y) in s.objects.iter().zip(&so.objects) {
                assert_eq!(x[2..], y[2..]);
            }
        }
    }

    // Probability 0: the prompt and its words stay; only the unnamed words are fresh.
    let c0 = fresh_config(0.0, true);
    let aug0 = Augment::new(&c0.model, &c0.train, data.iter());
    let (out0, fresh0) = aug0.apply_batch(&[&anchor], &c0.model, &mut rng);
    assert_eq!(out0[0].prompt, anchor.prompt);
    let objs = &out0[0].steps[0].objects;
    assert_eq!(objs[0][..2], [20.0, 30.0]);
    assert_eq!(objs[2][..2], [21.0, 30.0]);
    assert!(objs[1][1] >= vocab as f32 && objs[3][0] >= vocab as f32 && objs[3][1] >= vocab as f32);
    assert_eq!(fresh0.len(), 3 * w);
    // Neither: nothing is drawn and nothing changes.
    let none = fresh_config(0.0, false);
    let aug_none = Augment::new(&none.model, &none.train, data.iter());
    assert!(!aug_none.draws_fresh() && aug_none.unnamed().is_empty());
    let (same, no_rows) = aug_none.apply_batch(&[&anchor], &none.model, &mut rng);
    assert_eq!(same[0], anchor);
    assert!(no_rows.is_empty());
    // A feature outside the id features is a named error.
    let mut bad = tiny();
    bad.train.fresh_words = vec![5];
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("fresh_words") && e.contains('5'), "{e}");
    bad.train.fresh_words = vec![1];
    bad.train.fresh_probability = -0.1;
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("fresh_probability"), "{e}");
}

/// With `fresh_distractor_probability` 1, every word at the fresh features that the objects
/// carry and the prompt does not name is fresh (its own vector, the same at every step); the
/// prompt's words and the objects' other features stay. 0 changes nothing.
#[test]
fn distractor_words_can_be_fresh_too() {
    use astra_policy::augment::Augment;
    use rand::SeedableRng;
    let anchor = scene(&[20, 30, 9], &[(20, 30), (20, 31), (21, 30), (22, 35)], 3);
    let data = [anchor.clone()];
    let mut c = fresh_config(0.0, false);
    c.train.fresh_distractor_probability = 1.0;
    c.validate().expect("valid");
    let vocab = c.model.vocab_size as u32;
    let aug = Augment::new(&c.model, &c.train, data.iter());
    assert!(aug.draws_fresh());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (out, fresh) = aug.apply_batch(&[&anchor], &c.model, &mut rng);
    let t = &out[0];
    assert_eq!(t.prompt, anchor.prompt);
    // 31, 21, 22, 35: four words, four rows.
    assert_eq!(fresh.len(), 4 * c.model.width);
    let first = &t.steps[0].objects;
    for (s, so) in t.steps.iter().zip(&anchor.steps) {
        for ((x, y), x0) in s.objects.iter().zip(&so.objects).zip(first) {
            for f in 0..2 {
                let named = anchor.prompt.contains(&(y[f] as u32));
                assert_eq!(x[f] as u32 >= vocab, !named, "{y:?} became {x:?}");
                assert_eq!(x[f], x0[f], "the same word at every step");
            }
            assert_eq!(x[2..], y[2..]);
        }
    }
    // Two different words never share a vector: kind 21 and 22 stay apart.
    assert_ne!(first[2][0], first[3][0]);
    // The target still is the only object with the prompt's kind and colour.
    let named = first
        .iter()
        .filter(|x| x[0] == 20.0 && x[1] == 30.0)
        .count();
    assert_eq!(named, 1);
    // Probability 0 (the default): nothing changes.
    let c0 = fresh_config(0.0, false);
    assert_eq!(c0.train.fresh_distractor_probability, 0.0);
    let aug0 = Augment::new(&c0.model, &c0.train, data.iter());
    assert!(!aug0.draws_fresh());
    let (same, rows) = aug0.apply_batch(&[&anchor], &c0.model, &mut rng);
    assert_eq!(same[0], anchor);
    assert!(rows.is_empty());
    let mut bad = fresh_config(0.0, false);
    bad.train.fresh_distractor_probability = 2.0;
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("fresh_distractor_probability"), "{e}");
}

/// With `fresh_all_probability` 1 (and no word-by-word draw), every word the prompt names at
/// the fresh features is fresh at once, the same vector in the prompt and on its objects; the
/// words the prompt does not name and the other features stay. Out of [0, 1]: a named error.
#[test]
fn all_prompt_words_can_be_fresh_at_once() {
    use astra_policy::augment::Augment;
    use rand::SeedableRng;
    let anchor = scene(&[20, 30, 9], &[(20, 30), (20, 31), (21, 30), (22, 35)], 3);
    let data = [anchor.clone()];
    let mut c = fresh_config(0.0, false);
    c.train.fresh_all_probability = 1.0;
    c.validate().expect("valid");
    let vocab = c.model.vocab_size as u32;
    let aug = Augment::new(&c.model, &c.train, data.iter());
    assert!(aug.draws_fresh());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (out, fresh) = aug.apply_batch(&[&anchor], &c.model, &mut rng);
    let t = &out[0];
    // Kind 20 and colour 30: two words, two rows; word 9 is not at a fresh feature.
    assert_eq!(fresh.len(), 2 * c.model.width);
    assert!(t.prompt[0] >= vocab && t.prompt[1] >= vocab && t.prompt[0] != t.prompt[1]);
    assert_eq!(t.prompt[2], 9);
    for (s, so) in t.steps.iter().zip(&anchor.steps) {
        for (x, y) in s.objects.iter().zip(&so.objects) {
            for f in 0..2 {
                let want = match y[f] as u32 {
                    20 if f == 0 => t.prompt[0],
                    30 if f == 1 => t.prompt[1],
                    w => w,
                };
                assert_eq!(x[f] as u32, want, "{y:?} became {x:?}");
            }
            assert_eq!(x[2..], y[2..]);
        }
    }
    // The target is still the only object with the prompt's kind and colour.
    let named = t.steps[0]
        .objects
        .iter()
        .filter(|x| x[0] as u32 == t.prompt[0] && x[1] as u32 == t.prompt[1])
        .count();
    assert_eq!(named, 1);
    // 0 (the default) draws nothing.
    let c0 = fresh_config(0.0, false);
    assert_eq!(c0.train.fresh_all_probability, 0.0);
    assert!(!Augment::new(&c0.model, &c0.train, data.iter()).draws_fresh());
    let mut bad = fresh_config(0.0, false);
    bad.train.fresh_all_probability = 1.5;
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("fresh_all_probability"), "{e}");
}

/// Colour `c` on the last object (a distractor) of every step of every trajectory, and in no
/// prompt (`c` there becomes `c + 1`).
fn distractor_only_colour(data: &mut [Trajectory], c: u32) {
    for t in data {
        for w in &mut t.prompt {
            if *w == c {
                *w = c + 1;
            }
        }
        for s in &mut t.steps {
            if let Some(o) = s.objects.last_mut() {
                o[1] = c as f32;
            }
        }
    }
}

/// Training with fresh words runs, and the row of a word that only distractors carry does not
/// move from its initial draw (no gradient, no decay beyond AdamW's).
#[test]
fn training_with_fresh_words_leaves_unnamed_rows_as_drawn() {
    let mut c = fresh_config(0.5, true);
    c.train.epochs = 2;
    c.train.weight_decay = 0.0;
    c.train.cdl_alpha = 0.1;
    c.train.cdl_negatives = 1;
    c.train.validation_fraction = 0.0;
    let mut data = synthetic(&c.model, 12, 3, 21);
    distractor_only_colour(&mut data, 60);
    let out = tmp("fresh-train");
    let report = train(&c, &data, &syn(&c), &out, false, |_| {
        ControlFlow::Continue(())
    })
    .expect("trains");
    assert!(!report.interrupted);
    let init = Astra::seeded(&c.model, c.train.seed, &device()).expect("model");
    let (trained, _) = checkpoint::load(&out.join("last"), &device()).expect("loads");
    let row = |m: &Astra, r: usize| m.word_embedding(r).expect("in the vocabulary");
    assert_eq!(row(&trained, 60), row(&init, 60), "the unnamed row trained");
    assert_ne!(
        row(&trained, 1),
        row(&init, 1),
        "a named word did not train"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// A warm start with fresh words redraws the rows of the words kept fresh: the initial
/// checkpoint trained them (a distractor-only colour learned as "never the target"), and a
/// row that never trains again must hold what an untrained row holds.
#[test]
fn a_warm_start_with_fresh_words_redraws_the_unnamed_rows() {
    use astra_policy::init::redraw_word_rows;
    use astra_policy::train::train_from;
    let mut plain = tiny();
    plain.train.epochs = 2;
    plain.train.validation_fraction = 0.0;
    let mut data = synthetic(&plain.model, 12, 3, 21);
    distractor_only_colour(&mut data, 60);
    let first = tmp("warm-fresh-first");
    train(&plain, &data, &syn(&plain), &first, false, |_| {
        ControlFlow::Continue(())
    })
    .expect("trains");
    let (warm, _) = checkpoint::load(&first.join("last"), &device()).expect("loads");
    let seeded = Astra::seeded(&plain.model, plain.train.seed, &device()).expect("model");
    let row = |m: &Astra, r: usize| m.word_embedding(r).expect("in the vocabulary");
    assert_ne!(
        row(&warm, 60),
        row(&seeded, 60),
        "the distractor colour trained"
    );

    let mut c = fresh_config(0.0, true);
    c.train.epochs = 1;
    c.train.weight_decay = 0.0;
    c.train.validation_fraction = 0.0;
    let out = tmp("warm-fresh-second");
    train_from(
        &device(),
        &c,
        &data,
        &syn(&c),
        &out,
        false,
        Some(&first.join("last")),
        |_| ControlFlow::Continue(()),
    )
    .expect("trains from the warm start");
    let (trained, _) = checkpoint::load(&out.join("last"), &device()).expect("loads");
    let unnamed = astra_policy::augment::Augment::new(&c.model, &c.train, data.iter())
        .unnamed()
        .clone();
    assert!(
        unnamed.contains(&60) && !unnamed.contains(&61),
        "{unnamed:?}"
    );
    let redrawn = redraw_word_rows(warm, &unnamed, c.train.seed).expect("redraws");
    assert_eq!(row(&trained, 60), row(&redrawn, 60), "not the redrawn row");
    let norm = row(&trained, 60).iter().map(|x| x * x).sum::<f32>().sqrt();
    let expected = 0.02 * (c.model.width as f32).sqrt();
    assert!(
        (norm - expected).abs() < 0.3 * expected,
        "row norm {norm}, an untrained row has about {expected}"
    );
    // Rows of named words keep training from the warm start, not from a redraw: after one
    // epoch the trained row still points where the warm one did (a redrawn row would be at
    // a cosine near 0 with it).
    let (warm_again, _) = checkpoint::load(&first.join("last"), &device()).expect("loads");
    assert_eq!(row(&redrawn, 61), row(&warm_again, 61));
    let cosine = |a: &[f32], b: &[f32]| {
        let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
        let n = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
        dot / (n(a) * n(b))
    };
    let c = cosine(&row(&trained, 61), &row(&warm_again, 61));
    assert!(
        c > 0.9,
        "the named word's row moved to cosine {c} of its warm start"
    );
    let _ = std::fs::remove_dir_all(&first);
    let _ = std::fs::remove_dir_all(&out);
}

/// The vocabulary is part of a checkpoint: saved with the weights, required to load a
/// tokenizer, and a warm start or a resumed run with other words is refused.
#[test]
fn checkpoints_carry_their_vocabulary_and_refuse_another() {
    let mut cfg = tiny();
    cfg.train.epochs = 1;
    cfg.train.validation_fraction = 0.0;
    let data = synthetic(&cfg.model, 6, 2, 3);
    let words = syn(&cfg);
    let out = tmp("vocab-first");
    train(&cfg, &data, &words, &out, false, |_| {
        ControlFlow::Continue(())
    })
    .expect("trains");
    for sub in ["last", "best"] {
        assert_eq!(Vocabulary::read(&out.join(sub)).expect("saved"), words);
    }
    // Other words: the same ids, one renamed.
    let mut text = words.text();
    text = text.replacen("w2\n", "apple\n", 1);
    let other = Vocabulary::from_text(&text, "other").expect("valid");
    let second = tmp("vocab-second");
    let e = astra_policy::train::train_from(
        &device(),
        &cfg,
        &data,
        &other,
        &second,
        false,
        Some(&out.join("last")),
        |_| ControlFlow::Continue(()),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("id 2") && e.contains("apple"), "{e}");
    let e = train(&cfg, &data, &other, &out, true, |_| {
        ControlFlow::Continue(())
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("vocabulary"), "{e}");
    // A vocabulary longer than the word table is refused before anything is written.
    let long = Vocabulary::synthetic(cfg.model.vocab_size + 1);
    let third = tmp("vocab-third");
    let e = train(&cfg, &data, &long, &third, false, |_| {
        ControlFlow::Continue(())
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("vocab_size"), "{e}");
    assert!(!third.join("last").exists());
    // A checkpoint folder without vocab.txt.
    std::fs::remove_file(out.join("best").join("vocab.txt")).unwrap();
    let e = Vocabulary::read(&out.join("best")).unwrap_err().to_string();
    assert!(e.contains("vocab.txt") && e.contains("trained with"), "{e}");
    for d in [out, second, third] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The tiny configuration for one epoch on every trajectory (no validation split).
fn one_epoch() -> Config {
    let mut c = tiny();
    c.train.epochs = 1;
    c.train.validation_fraction = 0.0;
    c
}

/// A warm start may change the binned input maps (they own no parameters) and then runs with
/// the configuration given, not the one the weights were trained with: its first step's loss
/// is the new inputs' (a model left on the old maps would repeat the old loss exactly), and
/// the checkpoints it writes carry the new maps. Any other difference is refused.
#[test]
fn a_warm_start_may_rebin_the_inputs_and_then_runs_with_the_new_maps() {
    use astra_policy::train::train_from;
    let mut old = one_epoch();
    old.model.object_bins = vec![unit_bins(4, 0), unit_bins(6, 2)];
    let data = synthetic(&old.model, 8, 3, 5);
    let first = tmp("rebin-first");
    train(&old, &data, &syn(&old), &first, false, |_| {
        ControlFlow::Continue(())
    })
    .expect("trains");
    let first_loss = |c: &Config, name: &str| {
        let out = tmp(name);
        let mut loss = None;
        train_from(
            &device(),
            c,
            &data,
            &syn(c),
            &out,
            false,
            Some(&first.join("last")),
            |p| {
                loss.get_or_insert(p.loss);
                ControlFlow::Continue(())
            },
        )
        .map(|_| (loss.expect("one step at least"), out))
    };
    let (same, same_out) = first_loss(&old, "rebin-same").expect("the same maps");
    let mut new = old.clone();
    new.model.object_bins = vec![unit_bins(4, 0)];
    assert!(new.model.same_parameters(&old.model) && new.model != old.model);
    let (rebinned, out) = first_loss(&new, "rebin-new").expect("rebinned inputs are allowed");
    assert_ne!(same, rebinned, "the warm start ran with the old maps");
    for sub in ["last", "best"] {
        let (model, saved) = checkpoint::load(&out.join(sub), &device()).expect("loads");
        assert_eq!(saved.model, new.model, "{sub}");
        assert_eq!(model.config(), &new.model, "{sub}");
    }
    let mut wider = new.clone();
    wider.model.width = 48;
    assert!(!wider.model.same_parameters(&old.model));
    let e = first_loss(&wider, "rebin-wider").unwrap_err().to_string();
    assert!(e.contains("differs") && e.contains("object_bins"), "{e}");
    for d in [first, same_out, out] {
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// One epoch of `old` on synthetic data into a scratch folder: the data and the folder.
fn trained_first(old: &Config, name: &str) -> (Vec<Trajectory>, PathBuf) {
    let data = synthetic(&old.model, 8, 3, 5);
    let first = tmp(name);
    train(old, &data, &syn(old), &first, false, |_| {
        ControlFlow::Continue(())
    })
    .expect("trains");
    (data, first)
}

/// `new` trained from `first/last` (a warm start that adds parameters) into `tmp(name)`; the
/// run's folder and its last checkpoint, loaded.
fn grown_from(
    new: &Config,
    data: &[Trajectory],
    first: &std::path::Path,
    name: &str,
) -> (PathBuf, Astra, Config) {
    let out = tmp(name);
    astra_policy::train::train_from(
        &device(),
        new,
        data,
        &syn(new),
        &out,
        false,
        Some(&first.join("last")),
        |_| ControlFlow::Continue(()),
    )
    .expect("a warm start adding parameters");
    let (model, saved) = checkpoint::load(&out.join("last"), &device()).expect("loads");
    (out, model, saved)
}

/// The values of a logits tensor.
fn logit_values(t: &burn::tensor::Tensor<3>) -> Vec<f32> {
    t.clone()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32")
}

/// A warm start may add copy heads: every other weight comes from the checkpoint (the
/// dimensions no feature maps onto give the checkpoint's logits exactly), the copy heads
/// their seeded initialisation, and the run trains and writes a checkpoint with them that
/// loads as such. A checkpoint with copy heads is not loaded into a model without them.
#[test]
fn a_warm_start_may_add_copy_heads() {
    let mut old = one_epoch();
    old.model.object_bins = vec![unit_bins(4, 0), unit_bins(5, 1)];
    let (data, first) = trained_first(&old, "copy-first");
    let mut new = old.clone();
    new.model.copy_heads = true;
    assert_eq!(new.model.added_parameters(&old.model), Some(vec!["copy."]));
    assert_eq!(old.model.added_parameters(&new.model), None);
    let (trained, _) = checkpoint::load(&first.join("last"), &device()).expect("loads");
    let seeded = Astra::seeded(&new.model, new.train.seed, &device()).expect("seeded");
    let grown = checkpoint::load_weights_adding(seeded.clone(), &first.join("last"), &["copy."])
        .expect("a checkpoint without copy heads fills the rest");
    let refs: Vec<&Trajectory> = data.iter().collect();
    let batch = Batch::new(&refs, &new.model).expect("batch");
    let (a, b, s) = (
        trained.forward(&batch, true),
        grown.forward(&batch, true),
        seeded.forward(&batch, true),
    );
    let v = logit_values;
    for d in 2..new.model.action_dims() {
        assert_eq!(
            v(&a.logits[d]),
            v(&b.logits[d]),
            "dim {d}: not the checkpoint's weights"
        );
        assert_ne!(
            v(&s.logits[d]),
            v(&b.logits[d]),
            "dim {d}: the seeded weights stayed"
        );
    }
    let (out, model, saved) = grown_from(&new, &data, &first, "copy-grown");
    assert!(saved.model.copy_heads && model.config().copy_heads);
    let e = checkpoint::load_weights(
        Astra::new(&old.model, &device()).expect("old"),
        &out.join("last"),
    )
    .expect_err("copy weights in a model without copy heads")
    .to_string();
    assert!(e.contains("copy."), "{e}");
    for d in [first, out] {
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// A warm start may add word mentions (astra_policy::ModelConfig::word_mentions): the grown
/// model starts as the checkpoint it came from (the rows at zero: every logit the same), the
/// run trains and writes a checkpoint with them, and the rows have moved; a checkpoint with
/// them does not load into a model without them, nor one with other changes.
#[test]
fn a_warm_start_may_add_word_mentions() {
    let old = one_epoch();
    let (data, first) = trained_first(&old, "mention-first");
    let mut new = old.clone();
    new.model.word_mentions = true;
    assert_eq!(
        new.model.added_parameters(&old.model),
        Some(vec!["mention"])
    );
    assert_eq!(old.model.added_parameters(&new.model), None);
    let mut wider = new.clone();
    wider.model.width *= 2;
    assert_eq!(wider.model.added_parameters(&old.model), None);
    let (trained, _) = checkpoint::load(&first.join("last"), &device()).expect("loads");
    let seeded = Astra::seeded(&new.model, new.train.seed, &device()).expect("seeded");
    let grown = checkpoint::load_weights_adding(seeded, &first.join("last"), &["mention"])
        .expect("a checkpoint without mentions fills the rest");
    let refs: Vec<&Trajectory> = data.iter().collect();
    let batch = Batch::new(&refs, &new.model).expect("batch");
    let (a, b) = (trained.forward(&batch, true), grown.forward(&batch, true));
    for d in 0..new.model.action_dims() {
        assert_eq!(
            logit_values(&a.logits[d]),
            logit_values(&b.logits[d]),
            "dim {d}"
        );
    }
    let (out, model, saved) = grown_from(&new, &data, &first, "mention-grown");
    assert!(saved.model.word_mentions);
    let rows: Vec<f32> = model
        .mention
        .as_ref()
        .expect("rows")
        .val()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32");
    assert!(rows.iter().any(|x| *x != 0.0), "the rows trained");
    let e = checkpoint::load_weights(
        Astra::new(&old.model, &device()).expect("old"),
        &out.join("last"),
    )
    .expect_err("mention rows in a model without them")
    .to_string();
    assert!(e.contains("mention"), "{e}");
    for d in [first, out] {
        let _ = std::fs::remove_dir_all(&d);
    }
}
