//! `astra generate`: expert demonstrations for training, in the dataset format of
//! `astra_scenarios::dataset`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use astra_mpc::scenarios::dataset::{
    OBJECT_FEATURES, PROPRIO_FEATURES, episode_json, write_atomic,
};
use astra_mpc::scenarios::eval::{episode_seed, run_task};
use astra_mpc::scenarios::expert::{Expert, ExpertOptions};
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
}

/// What one written episode adds to the summary.
struct Written {
    index: usize,
    success: bool,
    grasp_attempts: usize,
    regrasps: usize,
    sim_time_s: f64,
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
    let tasks: Vec<_> = suite.split_tasks(split).collect();
    let (shard, count) = args.shard.unwrap_or((0, 1));
    let indices: Vec<usize> = (0..args.episodes).filter(|i| i % count == shard).collect();
    let episodes_dir = args.out.join("episodes");
    std::fs::create_dir_all(&episodes_dir)
        .with_context(|| format!("creating {}", episodes_dir.display()))?;
    let vocab = vocabulary(&suite.catalogue);
    let space = ActionSpace::default();
    let header = json!({
        "format": "astra-demos-v1",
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
    let done = AtomicUsize::new(0);
    let show = std::io::stderr().is_terminal();
    let wall = Instant::now();
    let results: Vec<anyhow::Result<Written>> = indices
        .par_iter()
        .map(|&i| {
            let task = tasks[i % tasks.len()];
            let seed = episode_seed(args.seed, "generate", i);
            let mut expert = Expert::new(
                suite.catalogue.clone(),
                ExpertOptions {
                    seed,
                    grasp_noise: (args.grasp_noise, 0.0),
                    ..ExpertOptions::default()
                },
            );
            let record = run_task(&model, &suite, split, task, seed, &mut expert, &mut |_| {})
                .with_context(|| format!("episode {i}"))?;
            let path = episodes_dir.join(format!("{i:06}.json"));
            write_atomic(
                &path,
                &format!("{}\n", episode_json(i, &record, &vocab, &space)),
            )
            .with_context(|| format!("writing {}", path.display()))?;
            let d = done.fetch_add(1, Ordering::Relaxed) + 1;
            if show {
                let w = 30;
                let filled = d * w / indices.len().max(1);
                eprint!(
                    "\r[{}{}] {d}/{} episodes",
                    "=".repeat(filled),
                    " ".repeat(w - filled),
                    indices.len()
                );
            }
            Ok(Written {
                index: i,
                success: record.success,
                grasp_attempts: record.grasp_attempts,
                regrasps: record.regrasps,
                sim_time_s: record.sim_time_s,
            })
        })
        .collect();
    if show {
        eprintln!();
    }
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
