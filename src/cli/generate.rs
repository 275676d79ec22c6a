//! `astra generate`: expert demonstrations for training, in the dataset format of
//! `astra_scenarios::dataset`.

use super::progress::Progress;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use astra_mpc::scenarios::dataset::{
    OBJECT_FEATURES, PROPRIO_FEATURES, episode_json, write_atomic,
};
use astra_mpc::scenarios::episode::{Actor, Policy};
use astra_mpc::scenarios::eval::{episode_seed, run_task};
#[cfg(feature = "policy")]
use astra_mpc::scenarios::expert::ForcedMiss;
use astra_mpc::scenarios::expert::{Expert, ExpertOptions, Labelled};
use astra_mpc::scenarios::language::vocabulary;
use astra_mpc::scenarios::{ActionSpace, Suite};
use clap::Args;
use rayon::prelude::*;
use serde_json::json;

use super::emit;

#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// The suite whose tasks to demonstrate (scenarios/suites/train.toml).
    #[arg(long)]
    suite: PathBuf,
    /// The split (default: the suite's first).
    #[arg(long)]
    split: Option<String>,
    /// Episodes in the whole dataset (a shard writes its part of them).
    #[arg(long)]
    episodes: usize,
    /// The output folder (created; existing episode files are replaced).
    #[arg(long)]
    out: PathBuf,
    /// Seed of the dataset: every episode's seed derives from it and the episode's index.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write only shard I of N (episodes with index ≡ I mod N); shards merge by copying their
    /// folders together.
    #[arg(long, value_parser = super::episode::parse_shard)]
    shard: Option<(usize, usize)>,
    /// Standard deviation of the expert's grasp position (m), so demonstrations contain failed
    /// grasps and the regrasps that recover from them.
    #[arg(long, default_value_t = 0.01)]
    grasp_noise: f64,
    /// Who acts: the scripted expert (default) or a trained Astra checkpoint (DAgger
    /// roll-outs; needs --label expert).
    #[arg(long, value_enum, default_value = "expert")]
    policy: super::episode::PolicyKind,
    /// The checkpoint folder of --policy astra.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Label every visited observation with the expert's clean keypose
    /// (`Expert::label`) and train on those labels (format astra-demos-v2): with the expert
    /// acting, its grasp noise is then only in what is executed (DART); with Astra acting,
    /// this is a DAgger round.
    #[arg(long, value_enum)]
    label: Option<LabelKind>,
    /// With --label: the chance per decision that the expert's label is executed instead
    /// of the actor's keypose (DAgger's β-mixture).
    #[arg(long, default_value_t = 0.0)]
    beta: f64,
    /// The actor's first K grasps close beside the object (`ExpertOptions::miss_first` for the
    /// expert, `ForcedMiss` for Astra), so the data shows the recovery from a miss; with
    /// --label expert the labels say what to do instead (go back up, regrasp).
    #[arg(long, default_value_t = 0)]
    miss_first: usize,
    /// Keep the episode files already in OUT (written whole, by the same command) and run
    /// only the missing ones: an interrupted run continues where it stopped.
    #[arg(long)]
    resume: bool,
}

/// Who labels the visited observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LabelKind {
    /// The scripted expert's stateless labeller.
    Expert,
}

/// What one written episode adds to the summary.
struct Written {
    index: usize,
    success: bool,
    grasp_attempts: usize,
    regrasps: usize,
    sim_time_s: f64,
}

/// The summary entry of an episode file already written (for `--resume`).
fn written_from(index: usize, v: &serde_json::Value) -> Option<Written> {
    (v.get("index")?.as_u64()? as usize == index).then_some(())?;
    Some(Written {
        index,
        success: v.get("success")?.as_bool()?,
        grasp_attempts: v.get("grasp_attempts")?.as_u64()? as usize,
        regrasps: v.get("regrasps")?.as_u64()? as usize,
        sim_time_s: 0.0,
    })
}

pub fn run(args: GenerateArgs) -> anyhow::Result<()> {
    let suite = Suite::from_file(&args.suite)?;
    let split = match &args.split {
        Some(s) => suite
            .split(s)
            .with_context(|| format!("{}: no split \"{s}\"", args.suite.display()))?,
        None => suite
            .splits
            .first()
            .with_context(|| format!("{}: the suite has no splits", args.suite.display()))?,
    };
    if !(args.grasp_noise.is_finite() && args.grasp_noise >= 0.0) {
        bail!("--grasp-noise must be a non-negative number of metres");
    }
    if !(0.0..=1.0).contains(&args.beta) {
        bail!("--beta must be in [0, 1], not {}", args.beta);
    }
    if args.label.is_none() && args.policy != super::episode::PolicyKind::Expert {
        bail!("--policy astra generates DAgger data: it needs --label expert");
    }
    if args.label.is_none() && args.beta > 0.0 {
        bail!("--beta needs --label expert");
    }
    let acting = super::episode::Acting::load(args.policy, args.checkpoint.as_ref(), &suite)?;
    let tasks: Vec<_> = suite.split_tasks(split).collect();
    let (shard, count) = args.shard.unwrap_or((0, 1));
    let indices: Vec<usize> = (0..args.episodes).filter(|i| i % count == shard).collect();
    let episodes_dir = args.out.join("episodes");
    if args.resume && args.out.join("dataset.json").is_file() {
        // The header must be this command's: a resume into another dataset would mix them.
        let old: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(args.out.join("dataset.json"))
                .context("reading dataset.json")?,
        )
        .with_context(|| format!("{}: dataset.json is not JSON", args.out.display()))?;
        for (key, want) in [
            ("seed", json!(args.seed)),
            ("episodes", json!(args.episodes)),
            ("grasp_noise_m", json!(args.grasp_noise)),
            ("actor", json!(args.policy.name())),
            ("beta", json!(args.beta)),
            ("miss_first", json!(args.miss_first)),
            ("runner", json!(astra_mpc::scenarios::episode::RUNNER)),
            ("object_features", json!(OBJECT_FEATURES)),
        ] {
            // Datasets from before dataset.json named its runner were generated open loop.
            let was = match (key, old.get(key)) {
                ("runner", None) => Some(json!("open-loop")),
                (_, v) => v.cloned(),
            };
            if was.as_ref().is_some_and(|v| *v != want) {
                bail!(
                    "--resume: {} was written with {key} = {}, this command gives {want}",
                    args.out.display(),
                    was.clone().unwrap_or_default()
                );
            }
        }
    }
    std::fs::create_dir_all(&episodes_dir)
        .with_context(|| format!("creating {}", episodes_dir.display()))?;
    let vocab = vocabulary(&suite.catalogue);
    let space = ActionSpace::default();
    let header = json!({
        "format": if args.label.is_some() { "astra-demos-v2" } else { "astra-demos-v1" },
        "actor": args.policy.name(),
        "labels": args.label.map(|_| "expert"),
        "beta": args.beta,
        "miss_first": args.miss_first,
        "runner": astra_mpc::scenarios::episode::RUNNER,
        "suite": suite.name,
        "split": split.name,
        "seed": args.seed,
        "episodes": args.episodes,
        "grasp_noise_m": args.grasp_noise,
        "action_space": {
            "lo": space.lo, "hi": space.hi,
            "position_bins": space.position_bins, "rotation_bins": space.rotation_bins,
            "bins": space.bins(),
        },
        "object_features": OBJECT_FEATURES,
        "proprio_features": PROPRIO_FEATURES,
        "vocab": "vocab.txt",
    });
    write_atomic(&args.out.join("dataset.json"), &format!("{header:#}\n"))
        .with_context(|| format!("writing {}", args.out.display()))?;
    vocab
        .save(args.out.join("vocab.txt"))
        .context("writing the vocabulary")?;
    let model = astra_mpc::robots::panda();
    let progress = Progress::new(indices.len(), "episodes", false);
    let wall = Instant::now();
    let results: Vec<anyhow::Result<Written>> = indices
        .par_iter()
        .map(|&i| {
            let task = tasks[i % tasks.len()];
            let seed = episode_seed(args.seed, "generate", i);
            let path = episodes_dir.join(format!("{i:06}.json"));
            if args.resume
                && let Some(w) = std::fs::read_to_string(&path)
                    .ok()
                    .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                    .and_then(|v| written_from(i, &v))
            {
                progress.skip();
                return Ok(w);
            }
            let expert = || {
                Expert::new(
                    suite.catalogue.clone(),
                    ExpertOptions {
                        seed,
                        grasp_noise: (args.grasp_noise, 0.0),
                        miss_first: args.miss_first,
                        ..ExpertOptions::default()
                    },
                )
            };
            let mut policy: Box<dyn Policy> = match (&acting, args.label) {
                (super::episode::Acting::Expert, None) => Box::new(expert()),
                (super::episode::Acting::Expert, Some(_)) => Box::new(Labelled::new(
                    Box::new(expert()),
                    Actor::Expert,
                    Expert::new(suite.catalogue.clone(), ExpertOptions::default()),
                    args.beta,
                    seed,
                )),
                #[cfg(feature = "policy")]
                (super::episode::Acting::Astra(p), _) => Box::new(Labelled::new(
                    if args.miss_first > 0 {
                        Box::new(ForcedMiss::new(
                            Box::new(p.fresh()),
                            suite.catalogue.clone(),
                            args.miss_first,
                        ))
                    } else {
                        Box::new(p.fresh())
                    },
                    Actor::Learner,
                    Expert::new(suite.catalogue.clone(), ExpertOptions::default()),
                    args.beta,
                    seed,
                )),
            };
            let record = run_task(
                &model,
                &suite,
                split,
                task,
                seed,
                policy.as_mut(),
                &mut |_| {},
            )
            .with_context(|| format!("episode {i}"))?;
            write_atomic(
                &path,
                &format!(
                    "{}\n",
                    episode_json(i, &record, &vocab, &suite.catalogue, &space)
                ),
            )
            .with_context(|| format!("writing {}", path.display()))?;
            progress.tick("");
            Ok(Written {
                index: i,
                success: record.success,
                grasp_attempts: record.grasp_attempts,
                regrasps: record.regrasps,
                sim_time_s: record.sim_time_s,
            })
        })
        .collect();
    let mut rows = Vec::new();
    for r in results {
        rows.push(r?);
    }
    let successes = rows.iter().filter(|r| r.success).count();
    let summary = json!({
        "shard": [shard, count],
        "episodes": rows.len(),
        "successes": successes,
        "grasp_attempts": rows.iter().map(|r| r.grasp_attempts).sum::<usize>(),
        "regrasps": rows.iter().map(|r| r.regrasps).sum::<usize>(),
        "indices": rows.iter().map(|r| r.index).collect::<Vec<_>>(),
    });
    let summary_path = args.out.join(format!("summary-{shard}-of-{count}.json"));
    write_atomic(&summary_path, &format!("{summary:#}\n"))
        .with_context(|| format!("writing {}", summary_path.display()))?;
    let sim: f64 = rows.iter().map(|r| r.sim_time_s).sum();
    emit(&format!(
        "wrote {} episodes to {} ({} successful, {} regrasps); {:.0} s simulated in {:.1} s\n",
        rows.len(),
        args.out.display(),
        successes,
        summary["regrasps"],
        sim,
        wall.elapsed().as_secs_f64()
    ))?;
    Ok(())
}
