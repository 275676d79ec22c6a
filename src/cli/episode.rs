//! `astra run` and `astra eval`: episodes of a task suite with a policy in the simulator.

use super::progress::Progress;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use astra_mpc::physics::{Camera, save_gif};
#[cfg(feature = "policy")]
use astra_mpc::scenarios::ActionSpace;
use astra_mpc::scenarios::Suite;
use astra_mpc::scenarios::catalogue::Difficulty;
use astra_mpc::scenarios::episode::{EpisodeRecord, Outcome, Policy};
use astra_mpc::scenarios::eval::{
    FailureCause, Tally, classify, evaluate_split, first_grasp_error, first_grasp_errors, run_task,
    wilson,
};
#[cfg(feature = "policy")]
use astra_mpc::scenarios::expert::ForcedMiss;
use astra_mpc::scenarios::expert::{Expert, ExpertOptions};
#[cfg(feature = "policy")]
use astra_mpc::scenarios::learned::AstraPolicy;
use astra_mpc::scenarios::results;
use clap::{Args, ValueEnum};
use serde_json::{Value, json};

use super::emit;
use super::table::render;

/// Which policy acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PolicyKind {
    /// The scripted expert (privileged state, regrasps on failure).
    Expert,
    /// Astra: the checkpoint built into the binary (policy/checkpoints/astra-small), or
    /// --checkpoint DIR (as `astra train` writes: OUT/best).
    Astra,
}

impl PolicyKind {
    pub(crate) fn name(self) -> &'static str {
        match self {
            PolicyKind::Expert => "expert",
            PolicyKind::Astra => "astra",
        }
    }
}

/// The policy to act, loaded once and shared by every episode.
pub(crate) enum Acting {
    Expert,
    #[cfg(feature = "policy")]
    Astra(Box<AstraPolicy>),
}

impl Acting {
    pub(crate) fn load(
        kind: PolicyKind,
        checkpoint: Option<&PathBuf>,
        suite: &Suite,
    ) -> anyhow::Result<Self> {
        match (kind, checkpoint) {
            (PolicyKind::Expert, None) => Ok(Acting::Expert),
            (PolicyKind::Expert, Some(_)) => bail!("--checkpoint needs --policy astra"),
            #[cfg(not(feature = "policy"))]
            (PolicyKind::Astra, _) => {
                let _ = suite;
                bail!("this astra was built without the `policy` feature: only --policy expert")
            }
            #[cfg(feature = "policy")]
            (PolicyKind::Astra, None) => {
                let p = AstraPolicy::builtin(
                    astra_mpc::scenarios::language::vocabulary(&suite.catalogue),
                    suite.catalogue.clone(),
                    ActionSpace::default(),
                )
                .context("loading the built-in checkpoint")?;
                Ok(Acting::Astra(Box::new(p)))
            }
            #[cfg(feature = "policy")]
            (PolicyKind::Astra, Some(dir)) => {
                let p = AstraPolicy::load(
                    dir,
                    astra_mpc::scenarios::language::vocabulary(&suite.catalogue),
                    suite.catalogue.clone(),
                    ActionSpace::default(),
                )
                .with_context(|| format!("loading the checkpoint {}", dir.display()))?;
                Ok(Acting::Astra(Box::new(p)))
            }
        }
    }

    /// What the learned policy is, as result files name it (`None`: the expert).
    pub(crate) fn model_summary(&self) -> Option<results::ModelSummary> {
        match self {
            Acting::Expert => None,
            #[cfg(feature = "policy")]
            Acting::Astra(p) => {
                let m = p.model();
                let c = m.config();
                let name = |v: serde_json::Value| v.as_str().unwrap_or("?").to_string();
                Some(results::ModelSummary {
                    attention: name(json!(c.attention)),
                    decoding: name(json!(c.decoding)),
                    passes_per_decision: c.passes_per_decision(),
                    layers: c.layers,
                    width: c.width,
                    parameters: m.parameters(),
                    readout: name(json!(c.readout)),
                })
            }
        }
    }
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// A suite file (scenarios/suites/*.toml); a single scenario is a suite with one task.
    file: PathBuf,
    /// The policy: Astra (default: the built-in checkpoint) or the scripted expert.
    #[cfg_attr(feature = "policy", arg(long, value_enum, default_value_t = PolicyKind::Astra))]
    #[cfg_attr(
        not(feature = "policy"),
        arg(long, value_enum, default_value_t = PolicyKind::Expert)
    )]
    policy: PolicyKind,
    /// A checkpoint folder for --policy astra instead of the built-in one.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Seed of the episode (placement, start, prompt, policy noise).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The task to run (default: one drawn from the seed, among the split's tasks where
    /// --split is given).
    #[arg(long)]
    task: Option<String>,
    /// The split whose distractor count applies (default: the first split with the task).
    #[arg(long)]
    split: Option<String>,
    /// Standard deviation of the expert's grasp position (m) in the table plane.
    #[arg(long, default_value_t = 0.0)]
    grasp_noise: f64,
    /// Injected failures: the policy's first K grasps close beside the object.
    #[arg(long, default_value_t = 0)]
    miss_first: usize,
    /// The robot's collision shapes in the episodes (default: the suite's `collision_model`,
    /// capsules unless it says otherwise): `meshes` plans for the hulls of Franka's own
    /// collision meshes grown by 1 cm, which cover the real arm (the capsules leave up to 6 cm
    /// of it outside), and simulates those hulls.
    #[arg(long, value_enum)]
    collision_model: Option<CollisionArg>,
    /// Write an animated GIF of the episode (320×240, 10 frames per simulated second; each
    /// decision, its keypose and how it ended drawn across the top, the verdict at the end).
    #[arg(long)]
    render: Option<PathBuf>,
    /// Print the episode record as JSON (every decision included).
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A suite file (scenarios/suites/eval.toml).
    #[arg(required_unless_present = "merge")]
    suite: Option<PathBuf>,
    /// The policy: Astra (default: the built-in checkpoint) or the scripted expert.
    #[cfg_attr(feature = "policy", arg(long, value_enum, default_value_t = PolicyKind::Astra))]
    #[cfg_attr(
        not(feature = "policy"),
        arg(long, value_enum, default_value_t = PolicyKind::Expert)
    )]
    policy: PolicyKind,
    /// A checkpoint folder for --policy astra instead of the built-in one.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Episodes per split.
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Evaluation seed (every episode's seed derives from it, the split and the index).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Only these splits (default: all of the suite's).
    #[arg(long = "split")]
    splits: Vec<String>,
    /// Run only shard I of N (episodes with index ≡ I mod N), for batch schedulers; merge the
    /// JSON outputs with --merge.
    #[arg(long, value_parser = parse_shard)]
    shard: Option<(usize, usize)>,
    /// Standard deviation of the expert's grasp position (m) in the table plane.
    #[arg(long, default_value_t = 0.0)]
    grasp_noise: f64,
    /// Injected failures: the policy's first K grasps close beside the object (measures
    /// recovery: the success rate is then the share of injected failures recovered).
    #[arg(long, default_value_t = 0)]
    miss_first: usize,
    /// The robot's collision shapes in the episodes (default: the suite's `collision_model`,
    /// capsules unless it says otherwise): `meshes` plans for the hulls of Franka's own
    /// collision meshes grown by 1 cm, which cover the real arm (the capsules leave up to 6 cm
    /// of it outside), and simulates those hulls.
    #[arg(long, value_enum)]
    collision_model: Option<CollisionArg>,
    /// Write every failed episode to FILE, one JSON object per line (split, index, task, seed,
    /// why, its cause, the first grasp's errors, the object nearest each grasp that closed,
    /// decisions, grasp attempts): `astra run SUITE --split S --task T --seed SEED` replays one.
    #[arg(long)]
    failures: Option<PathBuf>,
    /// Replay every failed episode with the camera on and write DIR/SPLIT-TASK-SEED.gif for
    /// each (the decision, its keypose and how it ended drawn on the frames, the failure
    /// cause on the last ones) and DIR/index.html, a page showing them in a grid with their
    /// causes and the commands that replay them.
    /// The page lists this run's episodes: give each shard its own DIR.
    #[arg(long, value_name = "DIR", conflicts_with = "merge")]
    render_failures: Option<PathBuf>,
    /// Keep a journal in FILE: each finished episode is appended (and synced) as it ends, and
    /// when FILE already holds episodes of this same run (same suite, policy, checkpoint,
    /// seed, episodes, shard, splits and options) they are not run again, so an evaluation
    /// killed part-way continues where it stopped and prints what an uninterrupted run prints.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["merge", "render_failures"])]
    journal: Option<PathBuf>,
    /// Merge the JSON outputs of shards instead of running.
    #[arg(long, num_args = 1.., conflicts_with = "suite")]
    merge: Vec<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}`: expected I/N, e.g. 0/4"))?;
    let i: usize = i
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: I is not a number"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: N is not a number"))?;
    if n == 0 || i >= n {
        return Err(format!("`{s}`: need 0 <= I < N"));
    }
    Ok((i, n))
}

fn make_policy(
    kind: &Acting,
    suite: &Suite,
    seed: u64,
    grasp_noise: f64,
    miss_first: usize,
) -> Box<dyn Policy> {
    match kind {
        #[cfg(feature = "policy")]
        Acting::Astra(p) if miss_first > 0 => Box::new(ForcedMiss::new(
            Box::new(p.fresh()),
            suite.catalogue.clone(),
            miss_first,
        )),
        #[cfg(feature = "policy")]
        Acting::Astra(p) => Box::new(p.fresh()),
        Acting::Expert => Box::new(Expert::new(
            suite.catalogue.clone(),
            ExpertOptions {
                seed,
                grasp_noise: (grasp_noise, 0.0),
                miss_first,
                ..ExpertOptions::default()
            },
        )),
    }
}

fn load_suite(path: &Path) -> anyhow::Result<Suite> {
    Ok(Suite::from_file(path)?)
}

/// `--collision-model`: [`astra_mpc::scenarios::CollisionModel`] on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CollisionArg {
    /// The capsules of the built-in Panda.
    Capsules,
    /// The hulls of Franka's collision meshes, grown by the margin.
    Meshes,
}

impl CollisionArg {
    fn model(self) -> astra_mpc::scenarios::CollisionModel {
        match self {
            CollisionArg::Capsules => astra_mpc::scenarios::CollisionModel::Capsules,
            CollisionArg::Meshes => astra_mpc::scenarios::CollisionModel::Meshes,
        }
    }

    /// Sets the suite's collision model (results then carry the suite hash of the suite as
    /// run, so a table tells the two apart).
    fn apply(arg: Option<Self>, suite: &mut Suite) {
        if let Some(a) = arg {
            suite.collision_model = a.model();
        }
    }
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let mut suite = load_suite(&args.file)?;
    CollisionArg::apply(args.collision_model, &mut suite);
    let (split, task) = suite.resolve(args.task.as_deref(), args.split.as_deref(), args.seed)?;
    let model = suite.robot();
    let acting = Acting::load(args.policy, args.checkpoint.as_ref(), &suite)?;
    let mut policy = make_policy(
        &acting,
        &suite,
        args.seed,
        args.grasp_noise,
        args.miss_first,
    );
    let camera = Camera::tabletop(320, 240);
    let mut recording = astra_mpc::scenarios::gallery::Recording::default();
    let rendering = args.render.is_some();
    let mut on_step = |s: &mut astra_mpc::physics::Sim| {
        if rendering {
            recording.capture(s, &camera);
        }
    };
    let record = run_task(
        &model,
        &suite,
        split,
        task,
        args.seed,
        policy.as_mut(),
        &mut on_step,
    )?;
    if let Some(path) = &args.render {
        astra_mpc::scenarios::gallery::annotate(&mut recording, &record, suite.max_decision_steps);
        save_gif(&recording.frames, 10, path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        return Ok(emit(&format!(
            "{}\n",
            results::record_json(&record, args.policy.name())
        ))?);
    }
    let mut text = format!(
        "{} ({}, seed {}): \"{}\"\n{} after {} decisions: {} grasp attempts ({} regrasps), {} planning failures, {:.1} s simulated in {:.2} s ({:.0}x real time)\n",
        record.task,
        record.split,
        record.seed,
        record.prompt,
        if record.success { "success" } else { "failure" },
        record.decision_steps,
        record.grasp_attempts,
        record.regrasps,
        record.planning_failures,
        record.sim_time_s,
        record.wall_time_s,
        record.sim_time_s / record.wall_time_s.max(1e-9),
    );
    if let Some(f) = &record.failure {
        text.push_str(&format!("reason: {f}\n"));
    }
    if let Some(c) = classify(&record) {
        text.push_str(&format!("cause: {}\n", c.name()));
    }
    if let Some(e) = first_grasp_errors(&record, &suite.catalogue) {
        text.push_str(&format!(
            "first grasp: {:.1} mm from the target's centre, {:+.1} mm over the clean grasp, \
             its yaw {:.1}° off\n",
            1000.0 * e.lateral,
            1000.0 * e.height,
            e.yaw.to_degrees()
        ));
    } else if let Some(e) = first_grasp_error(&record) {
        text.push_str(&format!(
            "first grasp: {:.1} mm from the target's centre\n",
            1000.0 * e
        ));
    }
    let rows: Vec<Vec<String>> = record
        .steps
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let t = s.action.pose.translation.vector;
            vec![
                (i + 1).to_string(),
                format!("{:.3}", t.x),
                format!("{:.3}", t.y),
                format!("{:.3}", t.z),
                format!("{:?}", s.action.gripper).to_lowercase(),
                match &s.outcome {
                    Outcome::Reached => match s.raised_m {
                        Some(m) => format!("reached, its goal raised {:.1} cm", 100.0 * m),
                        None => "reached".into(),
                    },
                    Outcome::Preempted => "preempted (object left the hand)".into(),
                    Outcome::TimedOut => "timed out".into(),
                    Outcome::PlanningFailed(m) => format!("no plan: {m}"),
                    Outcome::Stopped(m) => format!("safe stop: {m}"),
                    Outcome::Interrupted(m) => format!("re-decided: {m}"),
                },
            ]
        })
        .collect();
    text.push_str(&render(
        &["step", "x", "y", "z", "gripper", "outcome"],
        &rows,
    ));
    Ok(emit(&text)?)
}

/// `count` of `of` in whole percent, "-" of none.
fn percent(count: usize, of: usize) -> String {
    if of == 0 {
        "-".to_string()
    } else {
        format!("{:.0}", 100.0 * count as f64 / of as f64)
    }
}

fn print_eval(report: &results::EvalReport, as_json: bool) -> anyhow::Result<()> {
    if as_json {
        return Ok(emit(&format!("{}\n", report.to_json()))?);
    }
    let overall = report.overall();
    // The splits in the run's order, then every split together.
    let mut tallies: Vec<(&str, &Tally)> =
        report.splits.iter().map(|(n, t)| (n.as_str(), t)).collect();
    tallies.push(("overall", &overall));
    let rows: Vec<Vec<String>> = tallies
        .iter()
        .map(|(name, t)| {
            let (lo, hi) = t.ci95();
            vec![
                name.to_string(),
                t.episodes.to_string(),
                t.successes.to_string(),
                format!("{:.1}", 100.0 * t.rate()),
                format!("{:.1}-{:.1}", 100.0 * lo, 100.0 * hi),
                format!("{:.2}", t.regrasps as f64 / t.episodes.max(1) as f64),
                format!("{:.1}", t.sim_time_s / t.wall_time_s.max(1e-9)),
                match (t.latency.quantile(0.5), t.latency.quantile(0.95)) {
                    (Some(a), Some(b)) => format!("{:.1} / {:.1}", 1e3 * a, 1e3 * b),
                    _ => "-".to_string(),
                },
            ]
        })
        .collect();
    let run = &report.run;
    let mut text = format!(
        "{} on {} (seed {}){}\n",
        run.policy,
        run.suite,
        run.seed,
        match report.coverage {
            results::Coverage::Shard(i, n) => format!(", shard {i}/{n}"),
            results::Coverage::Whole | results::Coverage::Merged(_) => String::new(),
        }
    );
    text.push_str(&render(
        &[
            "split",
            "episodes",
            "successes",
            "success %",
            "95% CI",
            "regrasps/ep",
            "x real time",
            "decision ms p50 / p95",
        ],
        &rows,
    ));
    // The failure taxonomy: failed episodes by cause, and how close the first grasps came.
    let used: Vec<FailureCause> = FailureCause::ALL
        .into_iter()
        .filter(|c| overall.causes.get(c).copied().unwrap_or(0) > 0)
        .collect();
    let rows: Vec<Vec<String>> = tallies
        .iter()
        .map(|(name, t)| {
            let mut r = vec![name.to_string()];
            r.extend(
                used.iter()
                    .map(|c| t.causes.get(c).copied().unwrap_or(0).to_string()),
            );
            r.push(match t.mean_first_grasp_error() {
                Some(e) => format!("{:.1}", 1000.0 * e),
                None => "-".into(),
            });
            r.push(percent(t.first_grasps_within_1cm, t.first_grasps));
            r.push(percent(t.first_grasps_within_2cm, t.first_grasps));
            // Over the grasps measured against the clean grasp ("-" for results written before
            // these columns existed).
            r.push(percent(
                t.first_grasps_height_within_1cm,
                t.first_grasps_posed,
            ));
            r.push(percent(
                t.first_grasps_yaw_within_10deg,
                t.first_grasps_posed,
            ));
            r
        })
        .collect();
    let mut header: Vec<&str> = vec!["split"];
    header.extend(used.iter().map(|c| c.name()));
    header.extend([
        "1st grasp mm",
        "<=1cm %",
        "<=2cm %",
        "height<=1cm %",
        "yaw<=10deg %",
    ]);
    text.push_str(
        "\nfailures by cause; the first grasp's distance to the target's centre, and its height \
         and yaw against the clean grasp's\n",
    );
    text.push_str(&render(&header, &rows));
    // Disturbed splits: how many were disturbed, recovered (held the target again), and how
    // fast.
    let rows: Vec<Vec<String>> = report
        .splits
        .iter()
        .filter(|(_, t)| t.disturbed > 0)
        .map(|(name, t)| {
            vec![
                name.clone(),
                t.disturbed.to_string(),
                percent(t.recovered, t.disturbed),
                match t.mean_recovery_s() {
                    Some(s) => format!("{s:.1}"),
                    None => "-".into(),
                },
            ]
        })
        .collect();
    if !rows.is_empty() {
        text.push_str(
            "\ndisturbances: episodes disturbed, share that held the target again, mean time \
             from the disturbance to holding it\n",
        );
        text.push_str(&render(
            &["split", "disturbed", "re-held %", "recovery s"],
            &rows,
        ));
    }
    // The same episodes by the paper's difficulty of their target (the ablation table's
    // grouping); results written before it was counted have none.
    if !overall.by_difficulty.is_empty() {
        let rows: Vec<Vec<String>> = Difficulty::ALL
            .iter()
            .filter_map(|d| {
                let &(n, k) = overall.by_difficulty.get(d)?;
                let (lo, hi) = wilson(k, n);
                Some(vec![
                    d.name().to_string(),
                    n.to_string(),
                    k.to_string(),
                    percent_1(k, n),
                    format!("{:.1}-{:.1}", 100.0 * lo, 100.0 * hi),
                ])
            })
            .collect();
        text.push_str("\nby difficulty of the target (all splits)\n");
        text.push_str(&render(
            &["difficulty", "episodes", "successes", "success %", "95% CI"],
            &rows,
        ));
    }
    Ok(emit(&text)?)
}

/// `count` of `of` in percent to one decimal, "-" of none.
fn percent_1(count: usize, of: usize) -> String {
    if of == 0 {
        "-".to_string()
    } else {
        format!("{:.1}", 100.0 * count as f64 / of as f64)
    }
}

/// Replays `failed` (episodes of `suite` at `path`) with the camera on: a GIF per episode in
/// `dir` and the page that shows them ([`astra_mpc::scenarios::gallery`]).
fn render_failures(
    dir: &Path,
    path: &Path,
    suite: &Suite,
    acting: &Acting,
    args: &EvalArgs,
    failed: &[EpisodeRecord],
) -> anyhow::Result<()> {
    use astra_mpc::scenarios::gallery::{self, Entry};
    use rayon::prelude::*;
    let model = suite.robot();
    let camera = Camera::tabletop(320, 240);
    let progress = Progress::new(failed.len(), "failures rendered", args.json);
    let mut policy_args = format!("--policy {}", args.policy.name());
    if let Some(c) = &args.checkpoint {
        policy_args.push_str(&format!(" --checkpoint {}", c.display()));
    }
    if args.grasp_noise > 0.0 {
        policy_args.push_str(&format!(" --grasp-noise {}", args.grasp_noise));
    }
    if args.miss_first > 0 {
        policy_args.push_str(&format!(" --miss-first {}", args.miss_first));
    }
    if let Some(c) = args.collision_model {
        policy_args.push_str(&format!(" --collision-model {}", c.model().name()));
    }
    let entries: Vec<anyhow::Result<Entry>> = failed
        .par_iter()
        .map(|r| {
            let split = suite
                .split(&r.split)
                .with_context(|| format!("no split {}", r.split))?;
            let task = suite
                .split_tasks(split)
                .find(|t| t.name == r.task)
                .with_context(|| format!("no task {} in {}", r.task, r.split))?;
            let mut policy = make_policy(acting, suite, r.seed, args.grasp_noise, args.miss_first);
            let (replay, mut recording) =
                gallery::record_task(&model, suite, split, task, r.seed, policy.as_mut(), &camera)
                    .with_context(|| format!("replaying {} {} seed {}", r.split, r.task, r.seed))?;
            let mismatch = (replay.success != r.success
                || replay.failure != r.failure
                || replay.decision_steps != r.decision_steps)
                .then(|| {
                    format!(
                        "evaluated: {} after {} decisions; replayed: {} after {}",
                        r.failure.as_deref().unwrap_or("success"),
                        r.decision_steps,
                        replay.failure.as_deref().unwrap_or("success"),
                        replay.decision_steps
                    )
                });
            gallery::annotate(&mut recording, &replay, suite.max_decision_steps);
            let file = gallery::gif_name(&r.split, &r.task, r.seed);
            save_gif(&recording.frames, 10, &dir.join(&file))
                .with_context(|| format!("writing {}", dir.join(&file).display()))?;
            progress.tick(&r.split);
            Ok(Entry {
                file,
                split: r.split.clone(),
                task: r.task.clone(),
                seed: r.seed,
                prompt: r.prompt.clone(),
                verdict: gallery::verdict(r),
                failure: r.failure.clone(),
                command: format!(
                    "astra run {} --split {} --task {} --seed {} {policy_args} --render {}",
                    path.display(),
                    r.split,
                    r.task,
                    r.seed,
                    gallery::gif_name(&r.split, &r.task, r.seed)
                ),
                mismatch,
            })
        })
        .collect();
    let entries = entries
        .into_iter()
        .collect::<anyhow::Result<Vec<Entry>>>()?;
    let title = format!(
        "{} failures of {} on {} (seed {}, {} episodes per split)",
        entries.len(),
        args.policy.name(),
        path.display(),
        args.seed,
        args.episodes
    );
    gallery::write_index(dir, &title, &entries)
        .with_context(|| format!("writing {}", dir.join("index.html").display()))?;
    if !args.json {
        eprintln!(
            "wrote {} GIFs and {}",
            entries.len(),
            dir.join("index.html").display()
        );
    }
    Ok(())
}

pub fn eval(args: EvalArgs) -> anyhow::Result<()> {
    if !args.merge.is_empty() {
        return merge(&args.merge, args.json);
    }
    let path = args.suite.as_ref().context("a suite file is required")?;
    let mut suite = load_suite(path)?;
    CollisionArg::apply(args.collision_model, &mut suite);
    let splits: Vec<String> = if args.splits.is_empty() {
        suite.splits.iter().map(|s| s.name.clone()).collect()
    } else {
        for s in &args.splits {
            if suite.split(s).is_none() {
                bail!(
                    "{}: no split \"{s}\" (splits: {})",
                    path.display(),
                    suite
                        .splits
                        .iter()
                        .map(|s| s.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
        args.splits.clone()
    };
    let acting = Acting::load(args.policy, args.checkpoint.as_ref(), &suite)?;
    let indices: Vec<usize> = match args.shard {
        Some((i, n)) => (0..args.episodes).filter(|k| k % n == i).collect(),
        None => (0..args.episodes).collect(),
    };
    if let Some(dir) = &args.render_failures {
        // Fail before the evaluation, not after it, when the folder cannot be made.
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let progress = Progress::new(indices.len() * splits.len(), "episodes", args.json);
    let checkpoint = match (args.policy, &args.checkpoint) {
        (PolicyKind::Expert, _) => None,
        (PolicyKind::Astra, Some(dir)) => Some(dir.display().to_string()),
        (PolicyKind::Astra, None) => builtin_name(),
    };
    let suite_hash = astra_mpc::scenarios::report::suite_hash(&suite);
    let run = results::EvalRun {
        policy: args.policy.name().to_string(),
        checkpoint: checkpoint.clone(),
        miss_first: args.miss_first,
        runner: astra_mpc::scenarios::episode::RUNNER.to_string(),
        split_filter: args.splits.clone(),
        suite: path.display().to_string(),
        suite_hash: Some(suite_hash),
        simulator: Some(astra_mpc::scenarios::episode::EpisodeParams::of(&suite).simulator()),
        seed: args.seed,
        episodes_per_split: args.episodes,
        model: acting.model_summary(),
    };
    let journal = match &args.journal {
        Some(file) => {
            // The run as the result file names it, less the suite's path and the split filter
            // (the suite's content and the splits run are what make the episodes these: a
            // journal resumes from a moved suite file), with what else does: the weights, not
            // only their folder (a folder trained again is another run), the shard, the splits
            // and the grasp noise.
            let mut header = json!(run);
            if let Some(m) = header.as_object_mut() {
                m.remove("suite");
                m.remove("split_filter");
                // The architecture: the checkpoint's digest pins it (and journals from before
                // it was recorded still resume).
                m.remove("model");
                m.insert(
                    "checkpoint_digest".into(),
                    json!(args.checkpoint.as_deref().map(checkpoint_digest)),
                );
                m.insert("shard".into(), json!(args.shard.map(|(i, n)| vec![i, n])));
                m.insert("splits".into(), json!(splits));
                m.insert("grasp_noise".into(), json!(args.grasp_noise));
            }
            Some(results::Journal::open(file, &header)?)
        }
        None => None,
    };
    let mut per_split: Vec<(String, Tally)> = Vec::new();
    let mut failed: Vec<Value> = Vec::new();
    let mut to_render: Vec<EpisodeRecord> = Vec::new();
    for name in &splits {
        // Episodes the journal holds are not run again.
        let todo: Vec<usize> = indices
            .iter()
            .copied()
            .filter(|&i| journal.as_ref().is_none_or(|j| j.done(name, i).is_none()))
            .collect();
        for _ in todo.len()..indices.len() {
            progress.skip();
        }
        let journal_error: std::sync::Mutex<Option<results::ResultsError>> = Default::default();
        let records = evaluate_split(
            &suite,
            name,
            &todo,
            args.seed,
            &|s| make_policy(&acting, &suite, s, args.grasp_noise, args.miss_first),
            &|index, r| {
                progress.tick(name);
                if let Some(j) = &journal {
                    let (t, f) = episode_entry(r, index, &suite);
                    if let Err(e) = j.record(name, index, &t, f.as_ref()) {
                        let mut slot = journal_error.lock().unwrap_or_else(|e| e.into_inner());
                        slot.get_or_insert(e);
                    }
                }
            },
        )?;
        if let Some(e) = journal_error
            .into_inner()
            .unwrap_or_else(|e| e.into_inner())
        {
            return Err(e.into());
        }
        // Every episode as a tally of its own, added in index order: the same sums whether it
        // ran now or was read from the journal.
        let mut ran = todo.iter().copied().zip(&records);
        let mut t = Tally::default();
        for &index in &indices {
            let (one, failure) = match journal.as_ref().and_then(|j| j.done(name, index)) {
                Some(e) => (e.tally.clone(), e.failure.clone()),
                None => {
                    let (i, r) = ran.next().context("an episode's record is missing")?;
                    debug_assert_eq!(i, index);
                    if !r.success && args.render_failures.is_some() {
                        to_render.push(r.clone());
                    }
                    episode_entry(r, index, &suite)
                }
            };
            t.merge(&one);
            failed.extend(failure);
        }
        per_split.push((name.clone(), t));
    }
    if let Some(file) = &args.failures {
        let mut text = String::new();
        for f in &failed {
            text.push_str(&serde_json::to_string(f)?);
            text.push('\n');
        }
        astra_fs::write_atomic(file, text.as_bytes())
            .with_context(|| format!("writing {}", file.display()))?;
    }
    let report = results::EvalReport {
        run,
        coverage: match args.shard {
            Some((i, n)) => results::Coverage::Shard(i as u64, n as u64),
            None => results::Coverage::Whole,
        },
        splits: per_split,
    };
    // The results first: a failure while rendering must not lose the evaluation.
    print_eval(&report, args.json)?;
    if let Some(dir) = &args.render_failures {
        render_failures(dir, path, &suite, &acting, &args, &to_render)?;
    }
    Ok(())
}

/// FNV-1a over the files of a checkpoint folder (absent files count as empty), in hex.
fn checkpoint_digest(dir: &std::path::Path) -> String {
    use astra_mpc::scenarios::report::{FNV_OFFSET, fnv1a};
    let h = ["config.json", "model.safetensors", "vocab.txt"]
        .iter()
        .fold(FNV_OFFSET, |h, f| {
            let h = fnv1a(h, &std::fs::read(dir.join(f)).unwrap_or_default());
            fnv1a(h, &[0xff]) // between files
        });
    format!("{h:016x}")
}

/// An episode as a tally of its own and, when it failed, its line of `--failures`.
fn episode_entry(r: &EpisodeRecord, index: usize, suite: &Suite) -> (Tally, Option<Value>) {
    let mut t = Tally::default();
    t.add(r, &suite.catalogue);
    let failure = results::FailureLine::of(r, index, &suite.catalogue).map(|f| f.to_json());
    (t, failure)
}

fn merge(files: &[PathBuf], as_json: bool) -> anyhow::Result<()> {
    let texts = files
        .iter()
        .map(|f| {
            let text =
                astra_fs::read_text(f).with_context(|| format!("reading {}", f.display()))?;
            Ok((f.display().to_string(), text))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let report = results::EvalReport::merge(&texts, astra_mpc::scenarios::episode::RUNNER)?;
    print_eval(&report, as_json)
}

/// How results name the built-in checkpoint.
fn builtin_name() -> Option<String> {
    #[cfg(feature = "policy")]
    return Some(format!("built-in {}", astra_mpc::policy::builtin::NAME));
    #[cfg(not(feature = "policy"))]
    None
}
