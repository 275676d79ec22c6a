//! `astra generate`: expert demonstrations for training, in the dataset format of
//! `astra_scenarios::dataset`.

use super::progress::Progress;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use astra_mpc::scenarios::dataset::{
    Episode, Header, OBJECT_FEATURES, PROPRIO_FEATURES, Summary, action_bins, episode,
};
use astra_mpc::scenarios::episode::{Actor, Policy};
use astra_mpc::scenarios::eval::{episode_seed, for_each_episode, run_task};
#[cfg(feature = "policy")]
use astra_mpc::scenarios::expert::ForcedMiss;
use astra_mpc::scenarios::expert::{Expert, ExpertOptions, Labelled};
use astra_mpc::scenarios::language::vocabulary;
use astra_mpc::scenarios::{ActionSpace, Suite};
use clap::Args;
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
fn written_from(index: usize, e: &Episode) -> Option<Written> {
    (e.index == index).then_some(Written {
        index,
        success: e.success,
        grasp_attempts: e.grasp_attempts,
        regrasps: e.regrasps,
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
    let (shard, count) = args.shard.unwrap_or((0, 1));
    let indices: Vec<usize> = (0..args.episodes).filter(|i| i % count == shard).collect();
    let episodes_dir = args.out.join("episodes");
    let runner = astra_mpc::scenarios::episode::RUNNER;
    if args.resume && args.out.join(astra_mpc::dataset::HEADER_FILE).is_file() {
        // The header must be this command's: a resume into another dataset would mix them.
        let old = Header::read(&args.out)?;
        // What the old header says (None: it does not say) against what this command gives.
        for (key, was, want) in [
            ("seed", Some(json!(old.seed)), json!(args.seed)),
            ("episodes", Some(json!(old.episodes)), json!(args.episodes)),
            (
                "grasp_noise_m",
                Some(json!(old.grasp_noise_m)),
                json!(args.grasp_noise),
            ),
            (
                "actor",
                old.actor.as_ref().map(|a| json!(a)),
                json!(args.policy.name()),
            ),
            ("beta", old.beta.map(|b| json!(b)), json!(args.beta)),
            (
                "miss_first",
                old.miss_first.map(|m| json!(m)),
                json!(args.miss_first),
            ),
            // Datasets from before the header named its runner were generated open loop.
            ("runner", Some(json!(old.runner())), json!(runner)),
            (
                "object_features",
                Some(json!(old.object_features)),
                json!(OBJECT_FEATURES),
            ),
        ] {
            if let Some(was) = was.filter(|v| *v != want) {
                bail!(
                    "--resume: {} was written with {key} = {was}, this command gives {want}",
                    args.out.display()
                );
            }
        }
    }
    std::fs::create_dir_all(&episodes_dir)
        .with_context(|| format!("creating {}", episodes_dir.display()))?;
    let vocab = vocabulary(&suite.catalogue);
    let space = ActionSpace::default();
    let header = Header {
        format: if args.label.is_some() {
            astra_mpc::dataset::FORMAT_V2
        } else {
            astra_mpc::dataset::FORMAT_V1
        }
        .to_string(),
        actor: Some(args.policy.name().to_string()),
        labels: args.label.map(|_| "expert".to_string()),
        beta: Some(args.beta),
        miss_first: Some(args.miss_first),
        runner: Some(runner.to_string()),
        suite: suite.name.clone(),
        split: split.name.clone(),
        seed: args.seed,
        episodes: args.episodes,
        grasp_noise_m: args.grasp_noise,
        action_space: action_bins(&space),
        object_features: OBJECT_FEATURES.iter().map(|f| f.to_string()).collect(),
        proprio_features: PROPRIO_FEATURES.iter().map(|f| f.to_string()).collect(),
        vocab: astra_mpc::dataset::VOCAB_FILE.to_string(),
    };
    header.write(&args.out)?;
    vocab
        .save(args.out.join("vocab.txt"))
        .context("writing the vocabulary")?;
    let model = suite.robot();
    let progress = Progress::new(indices.len(), "episodes", false);
    let wall = Instant::now();
    let rows: Vec<Written> = for_each_episode(
        &suite,
        split,
        &indices,
        &|i| episode_seed(args.seed, "generate", i),
        &|i, task, seed| -> anyhow::Result<Written> {
            let path = episodes_dir.join(Episode::file_name(i));
            if args.resume
                && let Some(w) = Episode::read(&path).ok().and_then(|e| written_from(i, &e))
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
            episode(i, &record, &vocab, &suite.catalogue, &space).write(&path)?;
            progress.tick("");
            Ok(Written {
                index: i,
                success: record.success,
                grasp_attempts: record.grasp_attempts,
                regrasps: record.regrasps,
                sim_time_s: record.sim_time_s,
            })
        },
    )?;
    let successes = rows.iter().filter(|r| r.success).count();
    let summary = Summary {
        shard: [shard, count],
        episodes: rows.len(),
        successes,
        grasp_attempts: rows.iter().map(|r| r.grasp_attempts).sum(),
        regrasps: rows.iter().map(|r| r.regrasps).sum(),
        indices: rows.iter().map(|r| r.index).collect(),
    };
    summary.write(&args.out)?;
    let sim: f64 = rows.iter().map(|r| r.sim_time_s).sum();
    emit(&format!(
        "wrote {} episodes to {} ({} successful, {} regrasps); {:.0} s simulated in {:.1} s\n",
        rows.len(),
        args.out.display(),
        successes,
        summary.regrasps,
        sim,
        wall.elapsed().as_secs_f64()
    ))?;
    Ok(())
}
