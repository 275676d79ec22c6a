//! `astra policy mask` (the attention matrices) and `astra train` (Astra on a dataset).

use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::{Context, bail};
use astra_mpc::policy::data::{Dataset, synthetic};
use astra_mpc::policy::mask::{Layout, Mask, TokenKind};
use astra_mpc::policy::plot::write_mask_png;
use astra_mpc::policy::train::train_on;
use astra_mpc::policy::{Attention, Config, Decoding};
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
    /// Describe a model configuration: sizes, parameter count, the two ablation switches.
    Info(InfoArgs),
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
    /// Configuration file (TOML, or a checkpoint's config.json).
    #[arg(long)]
    config: PathBuf,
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
    }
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
    let config = Config::load(&a.config)?;
    let device = astra_mpc::policy::device();
    let model = astra_mpc::policy::Astra::new(&config.model, &device)?;
    let m = &config.model;
    let params = model.parameters();
    if a.json {
        let text = serde_json::to_string(&json!({
            "parameters": params,
            "model": m,
            "train": config.train,
        }))?;
        return Ok(emit(&format!("{text}\n"))?);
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
    ];
    Ok(emit(&render(&["configuration", "value"], &rows))?)
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Configuration file (policy/configs/*.toml): [model] and [train].
    #[arg(long)]
    config: PathBuf,
    /// Dataset folder written by `astra generate`.
    #[arg(
        long,
        conflicts_with = "synthetic",
        required_unless_present = "synthetic"
    )]
    data: Option<PathBuf>,
    /// Train on N synthetic trajectories instead (astra_policy::data::synthetic: the action
    /// is the prompt-coloured object's position and yaw), for smoke tests and benchmarks.
    #[arg(long)]
    synthetic: Option<usize>,
    /// Output folder: last/ and best/ checkpoints, metrics.jsonl, curves.png.
    #[arg(long)]
    out: PathBuf,
    /// Continue from OUT/last (same configuration).
    #[arg(long)]
    resume: bool,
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
    let (data, source) = match (&a.data, a.synthetic) {
        (Some(dir), _) => {
            let ds = Dataset::load(dir, &config.model, config.train.seed)?;
            let total = ds.trajectories.len();
            let keep: Vec<_> = ds
                .trajectories
                .into_iter()
                .zip(&ds.success)
                .filter(|(_, ok)| **ok || !config.train.only_successful)
                .map(|(t, _)| t)
                .collect();
            let what = format!("{} ({} of {total} episodes)", dir.display(), keep.len());
            (keep, what)
        }
        (None, Some(n)) => (
            synthetic(
                &config.model,
                n,
                config.model.max_steps.min(8),
                config.train.seed,
            ),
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
    let report = train_on(&device, &config, &data, &a.out, a.resume, |p| {
        if show {
            let w = 30;
            let filled = p.step * w / p.total_steps.max(1);
            eprint!(
                "\r[{}{}] step {}/{} epoch {} loss {:.4}   ",
                "=".repeat(filled.min(w)),
                " ".repeat(w - filled.min(w)),
                p.step,
                p.total_steps,
                p.epoch + 1,
                p.loss
            );
        }
        ControlFlow::Continue(())
    })?;
    if show {
        eprintln!();
    }
    // The checkpoints carry the dataset's vocabulary, so `astra run --policy astra` tokenises
    // prompts the way the training data was.
    if let Some(dir) = &a.data {
        let vocab = dir.join("vocab.txt");
        if vocab.is_file() {
            for sub in ["last", "best"] {
                let to = a.out.join(sub).join("vocab.txt");
                if to.parent().is_some_and(|p| p.is_dir()) {
                    std::fs::copy(&vocab, &to).with_context(|| {
                        format!("copying {} to {}", vocab.display(), to.display())
                    })?;
                }
            }
        }
    }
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
