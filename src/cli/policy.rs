//! `astra policy mask` (the attention matrices) and `astra train` (Astra on a dataset).

use super::progress::Progress;
use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::{Context, bail};
use astra_mpc::policy::data::{Dataset, synthetic};
use astra_mpc::policy::mask::{Layout, Mask, TokenKind};
use astra_mpc::policy::plot::write_mask_png;
use astra_mpc::policy::train::train_from;
use astra_mpc::policy::{Attention, Config, Decoding, Vocabulary};
use astra_mpc::scenarios::episode::RUNNER;
use clap::{Args, Subcommand};
use serde_json::json;

use super::emit;
use super::table::render;

#[derive(Debug, Subcommand)]
pub enum PolicyCommand {
    /// Print the decoding and encoding attention matrices of a trajectory layout: entry
    /// [i][j] = 1 when token i may attend to token j. JSON: `{"tokens":[{"kind","step",
    /// "index"}],"decoding":[[0/1]],"encoding":[[0/1]],"extra_entries"}`; --png draws them like
    /// the paper's figure (dark: masked; green: entries trajectory attention adds over causal
    /// attention; blue: action queries).
    Mask(MaskArgs),
    /// Describe a model configuration (sizes, parameter count, the ablation switches), or
    /// without --config the built-in checkpoint.
    Info(InfoArgs),
    /// Write a checkpoint for shipping: the weights (in half precision with --f16), the
    /// configuration and the vocabulary, nothing of the optimiser.
    Export(ExportArgs),
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The checkpoint folder (as `astra train` writes: OUT/best).
    #[arg(long)]
    checkpoint: PathBuf,
    /// The folder to write (created; its model.safetensors, config.json and vocab.txt are
    /// replaced).
    #[arg(long)]
    out: PathBuf,
    /// Round every weight to IEEE half precision (half the bytes).
    #[arg(long)]
    f16: bool,
    /// Write OUT/card.json: the recipe that made the checkpoint and, with --eval, the success
    /// rates an `astra eval --json` of it measured (what `astra policy info` shows for the
    /// built-in checkpoint).
    #[arg(long)]
    recipe: Option<String>,
    /// `astra eval --json` output files of this checkpoint for the card (the first is the
    /// main table; others, e.g. recovery with --miss-first, are listed after it).
    #[arg(long, requires = "recipe")]
    eval: Vec<PathBuf>,
    /// The checkpoint's name on the card (default: OUT's folder name), e.g. `astra-small`
    /// for a checkpoint exported elsewhere before it ships.
    #[arg(long, requires = "recipe")]
    name: Option<String>,
}

#[derive(Debug, Args)]
pub struct MaskArgs {
    /// L: prompt tokens.
    #[arg(long)]
    prompt_len: usize,
    /// M: tokens per state segment.
    #[arg(long)]
    state_len: usize,
    /// N: tokens per action segment (and action queries per step).
    #[arg(long)]
    action_len: usize,
    /// T: decision steps.
    #[arg(long)]
    steps: usize,
    /// Causal attention (the baseline) instead of trajectory attention.
    #[arg(long)]
    causal: bool,
    /// Token-level autoregressive decoding (no action queries) instead of action queries.
    #[arg(long)]
    autoregressive: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Draw both matrices into this PNG.
    #[arg(long)]
    png: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// Configuration file (TOML, or a checkpoint's config.json); without it, the built-in
    /// checkpoint: its name, recipe and measured success rates.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn letter(k: TokenKind) -> char {
    match k {
        TokenKind::Prompt => 'p',
        TokenKind::State => 's',
        TokenKind::Query => 'q',
        TokenKind::Action => 'a',
    }
}

fn grid(mask: &Mask, labels: &[String]) -> String {
    let w = labels.iter().map(String::len).max().unwrap_or(1);
    let mut s = String::new();
    for (i, l) in labels.iter().enumerate() {
        s.push_str(&format!("{l:>w$} "));
        for j in 0..mask.n {
            s.push(if mask.get(i, j) { '#' } else { '.' });
        }
        s.push('\n');
    }
    s
}

pub fn run(cmd: PolicyCommand) -> anyhow::Result<()> {
    match cmd {
        PolicyCommand::Mask(a) => mask(a),
        PolicyCommand::Info(a) => info(a),
        PolicyCommand::Export(a) => export(a),
    }
}

fn export(a: ExportArgs) -> anyhow::Result<()> {
    let device = astra_mpc::policy::device();
    let (model, config) = astra_mpc::policy::checkpoint::load(&a.checkpoint, &device)
        .with_context(|| format!("loading {}", a.checkpoint.display()))?;
    if a.out.canonicalize().ok() == a.checkpoint.canonicalize().ok() {
        bail!("--out must differ from --checkpoint");
    }
    let vocab = astra_mpc::policy::Vocabulary::read(&a.checkpoint)?;
    if a.f16 {
        astra_mpc::policy::checkpoint::save_f16(&model, &config, &vocab, &a.out)?;
    } else {
        astra_mpc::policy::checkpoint::save(&model, &config, &vocab, &a.out)?;
    }
    if let Some(recipe) = &a.recipe {
        let mut evals = Vec::new();
        for f in &a.eval {
            let v: serde_json::Value = serde_json::from_str(
                &astra_fs::read_text(f).with_context(|| format!("reading {}", f.display()))?,
            )
            .with_context(|| format!("{}: not JSON", f.display()))?;
            let order: Vec<String> = v["split_order"]
                .as_array()
                .with_context(|| format!("{}: not an `astra eval --json` file", f.display()))?
                .iter()
                .filter_map(|s| s.as_str().map(str::to_string))
                .collect();
            let mut splits: Vec<serde_json::Value> = order
                .iter()
                .map(|name| {
                    let t = &v["splits"][name];
                    json!({"split": name, "episodes": t["episodes"], "successes": t["successes"],
                           "success_rate": t["success_rate"], "ci95": t["ci95"],
                           "failures": t["failures"], "first_grasp": t["first_grasp"]})
                })
                .collect();
            let t = &v["overall"];
            splits.push(json!({"split": "overall", "episodes": t["episodes"],
                "successes": t["successes"], "success_rate": t["success_rate"], "ci95": t["ci95"],
                "failures": t["failures"], "first_grasp": t["first_grasp"]}));
            let mut command = format!(
                "astra eval {} --episodes {} --seed {}",
                v["suite"].as_str().unwrap_or("?"),
                v["episodes_per_split"],
                v["seed"]
            );
            for s in v["split_filter"].as_array().into_iter().flatten() {
                command.push_str(&format!(" --split {}", s.as_str().unwrap_or("?")));
            }
            if v["miss_first"].as_u64().unwrap_or(0) > 0 {
                command.push_str(&format!(" --miss-first {}", v["miss_first"]));
            }
            // Results that name no runner predate the Controller runner and ran open loop,
            // which this version no longer has: their command names the commit that has it.
            let runner = v["runner"].as_str().unwrap_or("open-loop");
            if runner != RUNNER {
                command.push_str(&format!(
                    " --runner {runner} (at commit 034f5f4, which has that runner)"
                ));
            }
            evals.push(json!({
                "command": command,
                "runner": runner,
                "checkpoint": v["checkpoint"],
                "simulator": v["simulator"],
                "splits": splits,
            }));
        }
        let mut card = json!({
            "name": a.name.clone().or_else(|| a.out.file_name().map(|n| n.to_string_lossy().into_owned())),
            "recipe": recipe,
            "parameters": model.parameters(),
            "weights": if a.f16 { "f16" } else { "f32" },
            "source": a.checkpoint.display().to_string(),
        });
        if let Some(first) = evals.first() {
            card["eval"] = first.clone();
        }
        if evals.len() > 1 {
            card["more_evals"] = json!(evals[1..]);
        }
        astra_mpc::policy::checkpoint::write_atomic(
            &a.out.join("card.json"),
            format!("{card:#}\n").as_bytes(),
        )?;
    }
    let bytes = std::fs::metadata(a.out.join(astra_mpc::policy::checkpoint::WEIGHTS))
        .map(|m| m.len())
        .unwrap_or(0);
    emit(&format!(
        "wrote {} ({} parameters, {:.2} MB of {} weights)\n",
        a.out.display(),
        model.parameters(),
        bytes as f64 / 1e6,
        if a.f16 { "f16" } else { "f32" }
    ))?;
    Ok(())
}

fn mask(a: MaskArgs) -> anyhow::Result<()> {
    if a.prompt_len == 0 || a.state_len == 0 || a.action_len == 0 {
        bail!("--prompt-len, --state-len and --action-len must be at least 1");
    }
    let size = a.prompt_len + a.steps * (a.state_len + 2 * a.action_len);
    if size > 4096 {
        bail!(
            "{size} tokens: the matrices would have {} entries; keep the layout under 4096 tokens",
            size * size
        );
    }
    let layout = Layout {
        prompt_len: a.prompt_len,
        state_len: a.state_len,
        action_len: a.action_len,
        steps: a.steps,
        attention: if a.causal {
            Attention::Causal
        } else {
            Attention::Trajectory
        },
        decoding: if a.autoregressive {
            Decoding::Autoregressive
        } else {
            Decoding::Queries
        },
    };
    let dec = layout.decoding();
    let enc = layout.encoding();
    let causal = Layout {
        attention: Attention::Causal,
        ..layout
    }
    .encoding();
    let extra = enc.count() as i64 - causal.count() as i64;
    let tokens = layout.tokens(true);
    if let Some(p) = &a.png {
        write_mask_png(p, &layout).with_context(|| format!("writing {}", p.display()))?;
    }
    if a.json {
        let text = serde_json::to_string(&json!({
            "tokens": tokens,
            "decoding": dec.rows(),
            "encoding": enc.rows(),
            "extra_entries": extra,
        }))?;
        return Ok(emit(&format!("{text}\n"))?);
    }
    let label = |t: &astra_mpc::policy::mask::Token| match t.step {
        Some(s) => format!("{}{}_{}", letter(t.kind), t.index + 1, s + 1),
        None => format!("{}{}", letter(t.kind), t.index + 1),
    };
    let dec_labels: Vec<String> = tokens.iter().map(label).collect();
    let enc_labels: Vec<String> = layout.tokens(false).iter().map(label).collect();
    let mut s = format!(
        "{} attention, {} decoding: {} tokens with queries, {} without\n\
         extra entries over causal attention (encoding matrix): {extra}\n\
         (row = output token, column = input token; # = may attend)\n\ndecoding matrix:\n",
        if a.causal { "causal" } else { "trajectory" },
        if a.autoregressive {
            "autoregressive"
        } else {
            "action-query"
        },
        dec.n,
        enc.n,
    );
    if dec.n <= 80 {
        s.push_str(&grid(&dec, &dec_labels));
        s.push_str("\nencoding matrix:\n");
        s.push_str(&grid(&enc, &enc_labels));
    } else {
        s.push_str("(too wide to print; use --json or --png)\n");
    }
    Ok(emit(&s)?)
}

fn info(a: InfoArgs) -> anyhow::Result<()> {
    use astra_mpc::policy::builtin;
    let device = astra_mpc::policy::device();
    let (config, card) = match &a.config {
        Some(path) => (Config::load(path)?, None),
        None => {
            let (_, config) = builtin::load(&device).context("the built-in checkpoint")?;
            let card: serde_json::Value = serde_json::from_str(builtin::CARD)
                .context("the built-in checkpoint's card.json")?;
            (config, Some(card))
        }
    };
    let model = astra_mpc::policy::Astra::new(&config.model, &device)?;
    let m = &config.model;
    let params = model.parameters();
    if a.json {
        let mut v = json!({
            "parameters": params,
            "model": m,
            "train": config.train,
        });
        if let Some(card) = &card {
            v["builtin"] = json!(builtin::NAME);
            v["card"] = card.clone();
        }
        let text = serde_json::to_string(&v)?;
        return Ok(emit(&format!("{text}\n"))?);
    }
    let mut text = String::new();
    if let Some(card) = &card {
        text.push_str(&format!(
            "built-in checkpoint {} (policy/checkpoints/{}); recipe: {}\n",
            builtin::NAME,
            builtin::NAME,
            card["recipe"].as_str().unwrap_or("?")
        ));
        if let Some(c) = card["eval"]["command"].as_str() {
            text.push_str(&format!("measured with: {c}\n"));
        }
        if let Some(sim) = card["eval"]["simulator"].as_str() {
            text.push_str(&format!("simulator: {sim}\n"));
        }
        if let Some(splits) = card["eval"]["splits"].as_array() {
            let rows: Vec<Vec<String>> = splits
                .iter()
                .map(|s| {
                    vec![
                        s["split"].as_str().unwrap_or("?").to_string(),
                        s["episodes"].to_string(),
                        format!("{:.1}", 100.0 * s["success_rate"].as_f64().unwrap_or(0.0)),
                        format!(
                            "{:.1}-{:.1}",
                            100.0 * s["ci95"][0].as_f64().unwrap_or(0.0),
                            100.0 * s["ci95"][1].as_f64().unwrap_or(0.0)
                        ),
                    ]
                })
                .collect();
            text.push_str(&render(
                &["split", "episodes", "success %", "95% CI"],
                &rows,
            ));
        }
        text.push('\n');
    }
    let rows = vec![
        vec![
            "parameters".into(),
            format!("{params} ({:.1}M)", params as f64 / 1e6),
        ],
        vec![
            "layers / heads / width".into(),
            format!("{} / {} / {}", m.layers, m.heads, m.width),
        ],
        vec![
            "attention".into(),
            format!("{:?}", m.attention).to_lowercase(),
        ],
        vec![
            "decoding".into(),
            format!("{:?}", m.decoding).to_lowercase(),
        ],
        vec!["action bins".into(), format!("{:?}", m.action_bins)],
        vec![
            "object / proprio features".into(),
            format!("{} / {}", m.object_features, m.proprio_features),
        ],
        vec!["CDL alpha".into(), format!("{}", config.train.cdl_alpha)],
        vec![
            "binned positions / tied heads / copy heads".into(),
            format!(
                "{} object, {} proprio / {} / {}",
                m.object_bins.len(),
                m.proprio_bins.len(),
                m.tie_heads,
                m.copy_heads
            ),
        ],
        vec![
            "word mentions".into(),
            format!(
                "{}{}",
                m.word_mentions,
                if m.mention_positions {
                    " (with prompt positions)"
                } else {
                    ""
                }
            ),
        ],
        vec![
            "position readout".into(),
            json!(m.readout).as_str().unwrap_or("?").to_string(),
        ],
    ];
    text.push_str(&render(&["configuration", "value"], &rows));
    Ok(emit(&text)?)
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Configuration file (policy/configs/*.toml): [model] and [train].
    #[arg(long)]
    config: PathBuf,
    /// Dataset folder written by `astra generate`; repeat to train on several (DAgger rounds
    /// aggregate the rounds' datasets; their vocabularies must be the same).
    #[arg(
        long,
        conflicts_with = "synthetic",
        required_unless_present = "synthetic"
    )]
    data: Vec<PathBuf>,
    /// Train on N synthetic trajectories instead (astra_policy::data::synthetic: the action
    /// is the prompt-coloured object's position and yaw), for smoke tests and benchmarks.
    #[arg(long)]
    synthetic: Option<usize>,
    /// With --synthetic: the vocabulary to save with the checkpoints (a `vocab.txt`, e.g.
    /// scenarios/vocab.txt, so the checkpoint can be run on a suite); default `<pad>`,
    /// `<unk>`, `w2`, `w3`, ... (a dataset brings its own).
    #[arg(long, conflicts_with = "data", requires = "synthetic")]
    vocab: Option<PathBuf>,
    /// Output folder: last/ and best/ checkpoints, metrics.jsonl, curves.png.
    #[arg(long)]
    out: PathBuf,
    /// Continue from OUT/last (same configuration).
    #[arg(long)]
    resume: bool,
    /// Start from this checkpoint's weights (same model configuration, but for its binned input
    /// maps `object_bins` and `proprio_bins`, which own no parameters) instead of a seeded
    /// initialisation, with a fresh optimiser: a warm start (a DAgger round from the last).
    #[arg(long)]
    init: Option<PathBuf>,
    /// Override the configuration's number of epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// Override the configuration's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Where to train: `cpu` (default), or `wgpu` / `wgpu:N` (a GPU through Vulkan or Metal) in
    /// a build with `--features wgpu`.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run_train(a: TrainArgs) -> anyhow::Result<()> {
    let mut config = Config::load(&a.config)?;
    if let Some(e) = a.epochs {
        config.train.epochs = e;
    }
    if let Some(s) = a.seed {
        config.train.seed = s;
    }
    config.validate()?;
    let device = astra_mpc::policy::device_named(&a.device)?;
    let (data, vocab, source) = match (a.data.first(), a.synthetic) {
        (Some(first), _) => {
            let mut keep = Vec::new();
            let mut parts = Vec::new();
            let mut vocab: Option<Vocabulary> = None;
            for dir in &a.data {
                let ds = Dataset::load(dir, &config.model, config.train.seed)?;
                match &vocab {
                    None => vocab = Some(ds.vocab.clone()),
                    Some(v) => ds.vocab.expect_same(
                        v,
                        &dir.display().to_string(),
                        &first.display().to_string(),
                    )?,
                }
                let total = ds.trajectories.len();
                let before = keep.len();
                // Labelled episodes (DART, DAgger) teach at every step, failed or not.
                keep.extend(
                    ds.trajectories
                        .into_iter()
                        .zip(ds.success.iter().zip(&ds.labelled))
                        .filter(|(_, (ok, labelled))| {
                            **ok || **labelled || !config.train.only_successful
                        })
                        .map(|(t, _)| t),
                );
                parts.push(format!(
                    "{} ({} of {total} episodes)",
                    dir.display(),
                    keep.len() - before
                ));
            }
            let vocab = vocab.context("no dataset")?;
            (keep, vocab, parts.join(", "))
        }
        (None, Some(n)) => (
            synthetic(
                &config.model,
                n,
                config.model.max_steps.min(8),
                config.train.seed,
            ),
            match &a.vocab {
                Some(f) => Vocabulary::from_text(
                    &astra_fs::read_text(f).with_context(|| format!("reading {}", f.display()))?,
                    &f.display().to_string(),
                )?,
                None => Vocabulary::synthetic(config.model.vocab_size),
            },
            format!("{n} synthetic trajectories"),
        ),
        (None, None) => bail!("give --data DIR or --synthetic N"),
    };
    if data.is_empty() {
        bail!("{source}: nothing to train on");
    }
    let show = std::io::stderr().is_terminal() && !a.json;
    if show {
        eprintln!("training on {source}");
    }
    // The total is known once training has read the data: the first report creates the line.
    let bar: std::sync::OnceLock<Progress> = std::sync::OnceLock::new();
    let report = train_from(
        &device,
        &config,
        &data,
        &vocab,
        &a.out,
        a.resume,
        a.init.as_deref(),
        |p| {
            let line = bar.get_or_init(|| Progress::new(p.total_steps, "steps", !show));
            line.set(
                p.step,
                &format!("epoch {}, loss {:.4}", p.epoch + 1, p.loss),
            );
            ControlFlow::Continue(())
        },
    )?;
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    if a.json {
        let epochs: Vec<_> = report
            .epochs
            .iter()
            .map(|e| {
                json!({
                    "epoch": e.epoch, "train_loss": e.train_loss,
                    "train_accuracy": e.train_accuracy,
                    "val_loss": if e.val_loss.is_finite() { json!(e.val_loss) } else { json!(null) },
                    "val_accuracy": e.val_accuracy, "tokens_per_second": e.tokens_per_second,
                })
            })
            .collect();
        let text = serde_json::to_string(&json!({
            "parameters": report.parameters,
            "train_trajectories": report.train_trajectories,
            "val_trajectories": report.val_trajectories,
            "epochs": epochs,
            "out": a.out,
        }))?;
        return Ok(emit(&format!("{text}\n"))?);
    }
    let rows: Vec<Vec<String>> = report
        .epochs
        .iter()
        .map(|e| {
            vec![
                (e.epoch + 1).to_string(),
                format!("{:.4}", e.train_loss),
                format!("{:.3}", mean(&e.train_accuracy)),
                if e.val_loss.is_finite() {
                    format!("{:.4}", e.val_loss)
                } else {
                    "-".into()
                },
                if e.val_accuracy.is_empty() {
                    "-".into()
                } else {
                    format!("{:.3}", mean(&e.val_accuracy))
                },
                format!("{:.0}", e.tokens_per_second),
            ]
        })
        .collect();
    let mut s = format!(
        "{} parameters, {} training / {} validation trajectories\n",
        report.parameters, report.train_trajectories, report.val_trajectories
    );
    s.push_str(&render(
        &[
            "epoch",
            "train loss",
            "train acc",
            "val loss",
            "val acc",
            "tokens/s",
        ],
        &rows,
    ));
    if let Some(e) = report.epochs.last()
        && !e.val_accuracy.is_empty()
    {
        let names = ["x", "y", "z", "roll", "pitch", "yaw", "gripper"];
        let per: Vec<String> = e
            .val_accuracy
            .iter()
            .enumerate()
            .map(|(i, r)| format!("{} {:.3}", names.get(i).copied().unwrap_or("dim"), r))
            .collect();
        s.push_str(&format!(
            "validation accuracy by dimension: {}\n",
            per.join(", ")
        ));
    }
    s.push_str(&format!(
        "checkpoints in {0}/last and {0}/best, curves in {0}/curves.png\n",
        a.out.display()
    ));
    Ok(emit(&s)?)
}
