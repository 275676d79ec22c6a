//! Tables of evaluation results (`astra report DIR`): every file of `astra eval --json` (or
//! `--merge`) in a folder is a row, named by its file stem; the tables are the paper's
//! (`shared/astra-paper.tex`): success by split with Wilson 95 % intervals, the same episodes
//! by the target's difficulty, regrasps and the failure taxonomy per row, and the speed (the
//! policy's decision latency, wall time per episode, passes per decision). A row whose
//! cells hold another episode count than the other rows', or that was run on another suite
//! (path or content hash, [`suite_hash`]), another simulator or another seed, is flagged, not
//! hidden. Where the folder holds the rows of the paper's ablation (named as in
//! `policy/recipes/paper-study.sh`), each of the paper's orderings ([`PAPER_ORDERINGS`]) is
//! checked against them: the difference with its Newcombe 95 % interval, whether it holds, is
//! reversed or is not resolved by the episodes behind it, and for one that does not hold, the
//! failure causes that differ most.
//!
//! ```
//! use astra_scenarios::report::Report;
//! let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/results");
//! let report = Report::from_dir(dir)?;
//! assert!(report.rows.iter().any(|r| r.name == "astra-small-eval"));
//! assert!(report.markdown().contains("| row |"));
//! # Ok::<(), astra_scenarios::report::ReportError>(())
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::catalogue::Difficulty;
use crate::eval::{Latency, wilson};
use crate::results::{ModelSummary, latency_from_json};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The folder or a file in it could not be read.
    #[error("cannot read {path}: {reason}")]
    Io {
        /// What was read.
        path: PathBuf,
        /// Why not.
        reason: std::io::Error,
    },
    /// A result file is not valid JSON.
    #[error("{path}: not JSON: {reason}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        reason: String,
    },
    /// A result file lacks a count the tables need.
    #[error("{path}: {what}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// No file of the folder is an evaluation result.
    #[error("{0}: no evaluation results (the JSON of `astra eval --json`)")]
    Empty(PathBuf),
}

/// Successes of some episodes, with the Wilson 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    /// Episodes.
    pub episodes: u64,
    /// Successful ones.
    pub successes: u64,
}

impl Cell {
    /// The success rate (0 of none).
    pub fn rate(&self) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            self.successes as f64 / self.episodes as f64
        }
    }

    /// The Wilson 95 % interval of [`Self::rate`].
    pub fn ci95(&self) -> (f64, f64) {
        wilson(self.successes as usize, self.episodes as usize)
    }

    /// `89.0 (84.0–92.6)`, `-` of none.
    pub fn text(&self) -> String {
        if self.episodes == 0 {
            return "-".into();
        }
        let (lo, hi) = self.ci95();
        format!(
            "{:.1} ({:.1}–{:.1})",
            100.0 * self.rate(),
            100.0 * lo,
            100.0 * hi
        )
    }
}

/// One result file.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The file stem.
    pub name: String,
    /// The file.
    pub file: PathBuf,
    /// `astra` or `expert`, with the checkpoint where the file names one.
    pub policy: String,
    /// The suite file it ran, and the hash of its content where the result records one.
    pub suite: String,
    /// [`suite_hash`] of the suite it ran (results written before it was recorded have none).
    pub suite_hash: Option<String>,
    /// The simulator's settings ([`crate::results::EvalRun::simulator`]; none in results
    /// written before they were recorded).
    pub simulator: Option<String>,
    /// The evaluation seed.
    pub seed: Option<u64>,
    /// Forced misses per episode (`--miss-first`).
    pub miss_first: u64,
    /// Its splits, in its order.
    pub splits: Vec<(String, Cell)>,
    /// All its episodes.
    pub overall: Cell,
    /// Its episodes by the target's difficulty (empty for results written before it was
    /// counted).
    pub difficulty: BTreeMap<Difficulty, Cell>,
    /// Regrasps, summed.
    pub regrasps: u64,
    /// Failed episodes by cause.
    pub failures: BTreeMap<String, u64>,
    /// The policy's decision times, all splits (empty for results written before they were
    /// measured).
    pub latency: Latency,
    /// Wall seconds of its episodes, summed.
    pub wall_time_s: f64,
    /// The learned policy's architecture, where the result names it.
    pub model: Option<ModelSummary>,
    /// What sets it apart from the other rows (another episode count, suite or seed).
    pub flags: Vec<String>,
}

impl Row {
    /// The cell of split `name`.
    pub fn split(&self, name: &str) -> Option<Cell> {
        self.splits.iter().find(|(n, _)| n == name).map(|(_, c)| *c)
    }

    /// Reads the JSON of `astra eval --json` (or `--merge`).
    pub fn from_json(name: &str, file: &Path, v: &Value) -> Result<Self, ReportError> {
        let bad = |what: String| ReportError::Malformed {
            path: file.to_path_buf(),
            what,
        };
        let cell = |t: &Value, at: &str| -> Result<Cell, ReportError> {
            let n = |k: &str| {
                t[k].as_u64()
                    .ok_or_else(|| bad(format!("`{at}.{k}` is missing or not a count")))
            };
            let c = Cell {
                episodes: n("episodes")?,
                successes: n("successes")?,
            };
            if c.successes > c.episodes {
                return Err(bad(format!(
                    "`{at}`: {} successes of {} episodes",
                    c.successes, c.episodes
                )));
            }
            Ok(c)
        };
        let map = v["splits"]
            .as_object()
            .ok_or_else(|| bad("no `splits`: not a result of `astra eval --json`".into()))?;
        let mut order = split_order(v);
        for name in map.keys() {
            if !order.contains(name) {
                order.push(name.clone());
            }
        }
        let mut splits = Vec::new();
        for s in order.iter().filter(|s| map.contains_key(*s)) {
            splits.push((s.clone(), cell(&map[s], &format!("splits.{s}"))?));
        }
        let overall = cell(&v["overall"], "overall")?;
        let mut difficulty = BTreeMap::new();
        if let Some(m) = v["overall"]["difficulty"].as_object() {
            for (k, c) in m {
                let d = Difficulty::from_name(k)
                    .ok_or_else(|| bad(format!("`overall.difficulty`: unknown level `{k}`")))?;
                difficulty.insert(d, cell(c, &format!("overall.difficulty.{k}"))?);
            }
        }
        let failures = v["overall"]["failures"]
            .as_object()
            .map(|m| {
                m.iter()
                    .filter_map(|(k, n)| Some((k.clone(), n.as_u64()?)))
                    .collect()
            })
            .unwrap_or_default();
        let policy = match v["checkpoint"].as_str() {
            Some(c) => format!("{} ({c})", v["policy"].as_str().unwrap_or("?")),
            None => v["policy"].as_str().unwrap_or("?").to_string(),
        };
        Ok(Self {
            name: name.to_string(),
            file: file.to_path_buf(),
            policy,
            suite: v["suite"].as_str().unwrap_or("?").to_string(),
            suite_hash: v["suite_hash"].as_str().map(str::to_string),
            simulator: v["simulator"].as_str().map(str::to_string),
            seed: v["seed"].as_u64(),
            miss_first: v["miss_first"].as_u64().unwrap_or(0),
            splits,
            overall,
            difficulty,
            regrasps: v["overall"]["regrasps"].as_u64().unwrap_or(0),
            failures,
            latency: latency_from_json(&v["overall"])
                .map_err(|e| bad(format!("`overall`: {e}")))?,
            wall_time_s: v["overall"]["wall_time_s"].as_f64().unwrap_or(0.0),
            model: match &v["model"] {
                Value::Null => None,
                m => Some(
                    serde_json::from_value(m.clone())
                        .map_err(|e| bad(format!("`model` = {m}: {e}")))?,
                ),
            },
            flags: Vec::new(),
        })
    }
}

/// The rows of a folder and what sets them apart.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The rows, by name.
    pub rows: Vec<Row>,
    /// Every split of any row, in the order they first appear.
    pub splits: Vec<String>,
    /// Files of the folder that are not evaluation results (skipped).
    pub skipped: Vec<PathBuf>,
}

impl Report {
    /// Every `*.json` of `dir` that is an evaluation result, as a row named by its stem;
    /// other JSON files (no `splits`) are skipped and listed.
    pub fn from_dir(dir: impl AsRef<Path>) -> Result<Self, ReportError> {
        let dir = dir.as_ref();
        let io = |path: &Path, reason| ReportError::Io {
            path: path.to_path_buf(),
            reason,
        };
        let files = astra_fs::files_with_extension(dir, "json").map_err(|e| io(dir, e))?;
        let mut results = Vec::new();
        let mut skipped = Vec::new();
        for f in files {
            let text = astra_fs::read_text(&f).map_err(|e| io(&f, e))?;
            let v: Value = serde_json::from_str(text.trim()).map_err(|e| ReportError::Json {
                path: f.clone(),
                reason: e.to_string(),
            })?;
            if v.get("splits").is_none() {
                skipped.push(f);
                continue;
            }
            let name = f
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            results.push(Row::from_json(&name, &f, &v)?);
        }
        if results.is_empty() {
            return Err(ReportError::Empty(dir.to_path_buf()));
        }
        let mut report = Self::from_rows(results);
        report.skipped = skipped;
        Ok(report)
    }

    /// The report of `rows`, flagged against each other: a cell count other than the most
    /// common one among all rows' cells, a suite (path or hash) or seed other than the most
    /// common one.
    pub fn from_rows(mut rows: Vec<Row>) -> Self {
        // Columns in the order of the row with the most splits (the whole suite's), then any
        // others.
        let mut splits: Vec<String> = Vec::new();
        let mut by_size: Vec<&Row> = rows.iter().collect();
        by_size.sort_by_key(|r| std::cmp::Reverse(r.splits.len()));
        for r in by_size {
            for (s, _) in &r.splits {
                if !splits.contains(s) {
                    splits.push(s.clone());
                }
            }
        }
        let counts: Vec<u64> = rows
            .iter()
            .flat_map(|r| r.splits.iter().map(|(_, c)| c.episodes))
            .collect();
        let common_count = most_common(&counts);
        let suites: Vec<(String, Option<String>)> = rows
            .iter()
            .map(|r| (r.suite.clone(), r.suite_hash.clone()))
            .collect();
        let common_suite = most_common(&suites);
        let seeds: Vec<Option<u64>> = rows.iter().map(|r| r.seed).collect();
        let common_seed = most_common(&seeds);
        // The most common among the results that record their simulator; one that records
        // none, beside others that do, is flagged as such (its simulator is its binary's).
        let simulators: Vec<String> = rows.iter().filter_map(|r| r.simulator.clone()).collect();
        let common_simulator = most_common(&simulators);
        for r in &mut rows {
            let mut flags = Vec::new();
            if let Some(n) = common_count {
                let other: Vec<String> = r
                    .splits
                    .iter()
                    .filter(|(_, c)| c.episodes != n)
                    .map(|(s, c)| format!("{s} {}", c.episodes))
                    .collect();
                if !other.is_empty() {
                    flags.push(format!(
                        "episodes per cell differ from the others' {n}: {}",
                        other.join(", ")
                    ));
                }
            }
            if let Some((path, hash)) = &common_suite {
                if r.suite != *path {
                    flags.push(format!("another suite: {}", r.suite));
                } else if r.suite_hash.is_some() && hash.is_some() && r.suite_hash != *hash {
                    flags.push(format!(
                        "another version of {} (hash {})",
                        r.suite,
                        r.suite_hash.as_deref().unwrap_or("?")
                    ));
                }
            }
            match (&common_simulator, &r.simulator) {
                (Some(common), Some(sim)) if sim != common => {
                    flags.push(format!("another simulator: {sim}"));
                }
                (Some(_), None) => flags.push(
                    "simulator not recorded (written before f47f83f: its binary's simulator)"
                        .to_string(),
                ),
                _ => {}
            }
            if let Some(seed) = common_seed
                && r.seed != seed
            {
                flags.push(format!(
                    "another seed: {}",
                    r.seed.map_or("?".into(), |s| s.to_string())
                ));
            }
            if r.miss_first > 0 {
                flags.push(format!(
                    "recovery: first {} grasp(s) forced to miss",
                    r.miss_first
                ));
            }
            r.flags = flags;
        }
        Self {
            rows,
            splits,
            skipped: Vec::new(),
        }
    }

    /// The row named `name`.
    pub fn row(&self, name: &str) -> Option<&Row> {
        self.rows.iter().find(|r| r.name == name)
    }

    /// Each of the paper's orderings ([`PAPER_ORDERINGS`]) whose two rows are both here,
    /// checked: over all episodes and by difficulty.
    pub fn orderings(&self) -> Vec<Checked> {
        PAPER_ORDERINGS
            .iter()
            .filter_map(|o| {
                let (a, b) = (self.row(o.better)?, self.row(o.worse)?);
                let measure = |over: &str, ca: Cell, cb: Cell| {
                    let difference = difference(ca, cb);
                    Measured {
                        over: over.to_string(),
                        cells: (ca, cb),
                        difference,
                        verdict: Verdict::of(difference.1),
                    }
                };
                let mut measured = vec![measure("overall", a.overall, b.overall)];
                for d in Difficulty::ALL {
                    if let (Some(ca), Some(cb)) = (a.difficulty.get(&d), b.difficulty.get(&d)) {
                        measured.push(measure(d.name(), *ca, *cb));
                    }
                }
                let mut causes = Vec::new();
                if measured[0].verdict != Verdict::Holds {
                    let mut names: Vec<&String> = a.failures.keys().collect();
                    names.extend(b.failures.keys().filter(|k| !a.failures.contains_key(*k)));
                    for c in names {
                        let n = |r: &Row| r.failures.get(c).copied().unwrap_or(0) as i64;
                        let more = n(a) - n(b);
                        if more != 0 {
                            causes.push((c.clone(), more));
                        }
                    }
                    causes.sort_by_key(|(c, more)| (std::cmp::Reverse(*more), c.clone()));
                }
                Some(Checked {
                    ordering: *o,
                    measured,
                    causes,
                })
            })
            .collect()
    }

    /// The tables as Markdown: by split, by difficulty, regrasps and failures; then the flags.
    pub fn markdown(&self) -> String {
        let mut out = String::new();
        let line = |cells: Vec<String>| format!("| {} |\n", cells.join(" | "));
        // 1. By split.
        out.push_str(
            "Success by split, % (Wilson 95 % interval); episodes per cell in the last column.\n\n",
        );
        let mut head = vec!["row".to_string()];
        head.extend(self.splits.iter().cloned());
        head.extend(["overall".into(), "episodes".into()]);
        out.push_str(&line(head.clone()));
        out.push_str(&line(head.iter().map(|_| "---".to_string()).collect()));
        for r in &self.rows {
            let mut cells = vec![flagged(r)];
            cells.extend(
                self.splits
                    .iter()
                    .map(|s| r.split(s).map_or("-".into(), |c| c.text())),
            );
            cells.push(format!("**{}**", r.overall.text()));
            cells.push(per_cell(r));
            out.push_str(&line(cells));
        }
        // 2. By difficulty.
        out.push_str("\nThe same episodes by the target's difficulty, %.\n\n");
        let mut head = vec!["row".to_string()];
        head.extend(Difficulty::ALL.iter().map(|d| d.name().to_string()));
        out.push_str(&line(head.clone()));
        out.push_str(&line(head.iter().map(|_| "---".to_string()).collect()));
        for r in &self.rows {
            let mut cells = vec![flagged(r)];
            cells.extend(Difficulty::ALL.iter().map(|d| {
                r.difficulty
                    .get(d)
                    .map_or("-".into(), |c| format!("{} of {}", c.text(), c.episodes))
            }));
            out.push_str(&line(cells));
        }
        // 3. Regrasps and failures.
        let mut causes: Vec<String> = Vec::new();
        for r in &self.rows {
            for (c, n) in &r.failures {
                if *n > 0 && !causes.contains(c) {
                    causes.push(c.clone());
                }
            }
        }
        out.push_str("\nRegrasps per episode and failed episodes by cause (all splits).\n\n");
        let mut head = vec!["row".to_string(), "regrasps/episode".to_string()];
        head.extend(causes.iter().cloned());
        out.push_str(&line(head.clone()));
        out.push_str(&line(head.iter().map(|_| "---".to_string()).collect()));
        for r in &self.rows {
            let mut cells = vec![
                flagged(r),
                format!(
                    "{:.2}",
                    r.regrasps as f64 / r.overall.episodes.max(1) as f64
                ),
            ];
            cells.extend(
                causes
                    .iter()
                    .map(|c| r.failures.get(c).copied().unwrap_or(0).to_string()),
            );
            out.push_str(&line(cells));
        }
        // The paper's orderings.
        let checked = self.orderings();
        if !checked.is_empty() {
            out.push_str(
                "\nThe paper's orderings: better less worse, percentage points (Newcombe 95 % \
                 interval), over all episodes and by the target's difficulty (every split's \
                 episodes); the paper's own difference beside it (its ablation table: seen \
                 tasks with 2-4 distractors only). The intervals hold the evaluation's episode \
                 noise for one training seed each, not the training seed's; of this many \
                 intervals, one may miss by chance.\n\n",
            );
            let head = [
                "paper: better > worse",
                "claim",
                "over",
                "measured",
                "difference, pp",
                "verdict",
                "paper, pp",
            ];
            out.push_str(&line(head.iter().map(|h| h.to_string()).collect()));
            out.push_str(&line(head.iter().map(|_| "---".to_string()).collect()));
            for c in &checked {
                for (k, m) in c.measured.iter().enumerate() {
                    let (d, (lo, hi)) = m.difference;
                    let level = Difficulty::ALL.iter().position(|l| l.name() == m.over);
                    let paper = match (c.ordering.paper, level) {
                        (Some(p), Some(i)) => format!("{:+.1}", p[i].0 - p[i].1),
                        _ => "-".into(),
                    };
                    let verdict = if m.verdict == Verdict::Holds {
                        m.verdict.name().to_string()
                    } else {
                        format!("**{}**", m.verdict.name())
                    };
                    out.push_str(&line(vec![
                        if k == 0 {
                            format!("`{}` > `{}`", c.ordering.better, c.ordering.worse)
                        } else {
                            String::new()
                        },
                        if k == 0 {
                            c.ordering.claim.to_string()
                        } else {
                            String::new()
                        },
                        m.over.clone(),
                        format!(
                            "{}/{} vs {}/{}",
                            m.cells.0.successes,
                            m.cells.0.episodes,
                            m.cells.1.successes,
                            m.cells.1.episodes
                        ),
                        format!(
                            "{:+.1} ({:+.1} to {:+.1})",
                            100.0 * d,
                            100.0 * lo,
                            100.0 * hi
                        ),
                        verdict,
                        paper,
                    ]));
                }
            }
            let differ: Vec<&Checked> = checked.iter().filter(|c| !c.causes.is_empty()).collect();
            if !differ.is_empty() {
                out.push_str(
                    "\nWhere the paper's ordering does not hold over all episodes, the failures \
                     that set the two rows apart (episodes the paper's better row failed more, \
                     or fewer, by cause):\n\n",
                );
                for c in differ {
                    let causes: Vec<String> = c
                        .causes
                        .iter()
                        .map(|(cause, more)| format!("{cause} {more:+}"))
                        .collect();
                    out.push_str(&format!(
                        "- `{}` vs `{}` ({}): {}\n",
                        c.ordering.better,
                        c.ordering.worse,
                        c.measured[0].verdict.name(),
                        causes.join(", ")
                    ));
                }
            }
        }
        // 4. Speed.
        out.push_str(
            "\nSpeed: the policy's decision latency (ms; median and 95th percentile over every \
             decision of the row, to within 2.2 %), wall time per episode (s, mean; episodes \
             run in parallel, so it counts the simulator and the planner beside the policy), \
             forward passes per decision.\n\n",
        );
        let head = [
            "row",
            "decisions",
            "decision ms p50",
            "decision ms p95",
            "episode s",
            "passes/decision",
            "architecture",
        ];
        out.push_str(&line(head.iter().map(|h| h.to_string()).collect()));
        out.push_str(&line(head.iter().map(|_| "---".to_string()).collect()));
        for r in &self.rows {
            let ms = |q: f64| {
                r.latency
                    .quantile(q)
                    .map_or("-".into(), |s| format!("{:.2}", 1e3 * s))
            };
            out.push_str(&line(vec![
                flagged(r),
                r.latency.count().to_string(),
                ms(0.5),
                ms(0.95),
                format!("{:.2}", r.wall_time_s / r.overall.episodes.max(1) as f64),
                r.model
                    .as_ref()
                    .map_or("-".into(), |m| m.passes_per_decision.to_string()),
                r.model.as_ref().map_or("-".into(), |m| {
                    format!(
                        "{} attention, {} decoding, {} x {}, {:.2}M parameters",
                        m.attention,
                        m.decoding,
                        m.layers,
                        m.width,
                        m.parameters as f64 / 1e6
                    )
                }),
            ]));
        }
        let flagged_rows: Vec<&Row> = self.rows.iter().filter(|r| !r.flags.is_empty()).collect();
        if !flagged_rows.is_empty() {
            out.push('\n');
            for r in flagged_rows {
                out.push_str(&format!("- ⚠ `{}`: {}\n", r.name, r.flags.join("; ")));
            }
        }
        out
    }

    /// The by-split table as a grouped bar chart ([`astra_policy::plot::write_bars`]): a group
    /// per split and one for overall, a bar per row with its Wilson interval as a whisker.
    #[cfg(feature = "policy")]
    pub fn bars(&self) -> astra_policy::plot::Bars {
        use astra_policy::plot::{Bar, BarSeries, Bars};
        let mut groups = self.splits.clone();
        groups.push("overall".into());
        let bar = |c: Cell| {
            let (lo, hi) = c.ci95();
            Bar {
                value: 100.0 * c.rate(),
                lo: 100.0 * lo,
                hi: 100.0 * hi,
            }
        };
        Bars {
            series: self
                .rows
                .iter()
                .map(|r| {
                    let mut bars: Vec<Option<Bar>> = self
                        .splits
                        .iter()
                        .map(|s| r.split(s).filter(|c| c.episodes > 0).map(bar))
                        .collect();
                    bars.push(Some(bar(r.overall)));
                    BarSeries {
                        label: r.name.clone(),
                        bars,
                    }
                })
                .collect(),
            groups,
        }
    }

    /// The tables as JSON: `{"splits", "rows": [{"name", "file", "policy", "suite",
    /// "suite_hash", "seed", "miss_first", "splits": {NAME: {"episodes", "successes",
    /// "success_rate", "ci95"}}, "overall", "difficulty", "regrasps_per_episode", "failures",
    /// "decisions", "decision_ms_p50", "decision_ms_p95", "episode_wall_s", "model", "flags"}],
    /// "skipped", "orderings": [{"better", "worse", "claim", "measured": [{"over", "better",
    /// "worse", "difference", "ci95", "verdict"}], "causes": [{"cause", "better_less_worse"}]}]}`
    /// (see [`Report::orderings`]).
    pub fn json(&self) -> Value {
        let cell = |c: &Cell| {
            let (lo, hi) = c.ci95();
            json!({
                "episodes": c.episodes,
                "successes": c.successes,
                "success_rate": c.rate(),
                "ci95": [lo, hi],
            })
        };
        json!({
            "splits": self.splits,
            "rows": self.rows.iter().map(|r| json!({
                "name": r.name,
                "file": r.file.display().to_string(),
                "policy": r.policy,
                "suite": r.suite,
                "suite_hash": r.suite_hash,
                "simulator": r.simulator,
                "seed": r.seed,
                "miss_first": r.miss_first,
                "splits": r.splits.iter().map(|(s, c)| (s.clone(), cell(c))).collect::<serde_json::Map<_, _>>(),
                "overall": cell(&r.overall),
                "difficulty": r.difficulty.iter().map(|(d, c)| (d.name().to_string(), cell(c))).collect::<serde_json::Map<_, _>>(),
                "regrasps_per_episode": r.regrasps as f64 / r.overall.episodes.max(1) as f64,
                "failures": r.failures,
                "decisions": r.latency.count(),
                "decision_ms_p50": r.latency.quantile(0.5).map(|s| 1e3 * s),
                "decision_ms_p95": r.latency.quantile(0.95).map(|s| 1e3 * s),
                "episode_wall_s": r.wall_time_s / r.overall.episodes.max(1) as f64,
                "model": r.model,
                "flags": r.flags,
            })).collect::<Vec<_>>(),
            "skipped": self.skipped.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "orderings": self.orderings().iter().map(|c| json!({
                "better": c.ordering.better,
                "worse": c.ordering.worse,
                "claim": c.ordering.claim,
                "measured": c.measured.iter().map(|m| json!({
                    "over": m.over,
                    "better": cell(&m.cells.0),
                    "worse": cell(&m.cells.1),
                    "difference": m.difference.0,
                    "ci95": [m.difference.1.0, m.difference.1.1],
                    "verdict": m.verdict.name(),
                })).collect::<Vec<_>>(),
                "causes": c.causes.iter().map(|(k, n)| json!({"cause": k, "better_less_worse": n})).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
        })
    }
}

/// One ordering of two rows that the paper reports (`shared/astra-paper.tex`: the ablation
/// table's ManiSkill columns, seen tasks with 2-4 distractors, by difficulty, and the ManiSkill
/// table): `better` succeeds more often than `worse`. Rows are named as in
/// `policy/recipes/paper-study.sh`, whose rows, like the paper's, have CDL only in the first
/// (`astra-cdl`), so every ordering but the last changes one switch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ordering {
    /// The row the paper finds better.
    pub better: &'static str,
    /// The row the paper finds worse.
    pub worse: &'static str,
    /// What the paper concludes from it.
    pub claim: &'static str,
    /// The paper's success rates (%) of `better` and `worse` at easy, medium and hard
    /// (its ablation table), where it reports them.
    pub paper: Option<[(f64, f64); 3]>,
}

/// The paper's ablation rows at easy / medium / hard (%, its Table "Ablation study", ManiSkill).
const PAPER_ASTRA_CDL: [f64; 3] = [93.83, 89.71, 83.50];
const PAPER_ASTRA: [f64; 3] = [91.33, 88.57, 75.00];
const PAPER_NO_TRAJECTORY: [f64; 3] = [86.33, 83.71, 76.00];
const PAPER_NO_QUERIES: [f64; 3] = [86.00, 80.86, 69.00];
const PAPER_GATO: [f64; 3] = [72.33, 76.00, 67.00];

const fn pair(a: [f64; 3], b: [f64; 3]) -> Option<[(f64, f64); 3]> {
    Some([(a[0], b[0]), (a[1], b[1]), (a[2], b[2])])
}

/// The orderings the paper reports between the rows of its ablation: CDL adds success, each
/// of trajectory attention and action queries adds success, and without both the model is
/// the Gato-like baseline that Astra beats (its ManiSkill table, every split).
pub const PAPER_ORDERINGS: [Ordering; 6] = [
    Ordering {
        better: "astra-cdl",
        worse: "astra",
        claim: "contrastive dynamics learning adds success",
        paper: pair(PAPER_ASTRA_CDL, PAPER_ASTRA),
    },
    Ordering {
        better: "astra",
        worse: "no-trajectory",
        claim: "trajectory attention adds success",
        paper: pair(PAPER_ASTRA, PAPER_NO_TRAJECTORY),
    },
    Ordering {
        better: "astra",
        worse: "no-queries",
        claim: "action queries add success",
        paper: pair(PAPER_ASTRA, PAPER_NO_QUERIES),
    },
    Ordering {
        better: "no-trajectory",
        worse: "gato",
        claim: "action queries add success without trajectory attention",
        paper: pair(PAPER_NO_TRAJECTORY, PAPER_GATO),
    },
    Ordering {
        better: "no-queries",
        worse: "gato",
        claim: "trajectory attention adds success without action queries",
        paper: pair(PAPER_NO_QUERIES, PAPER_GATO),
    },
    Ordering {
        better: "astra-cdl",
        worse: "gato",
        claim: "Astra beats the causal, autoregressive (Gato-like) backbone",
        paper: pair(PAPER_ASTRA_CDL, PAPER_GATO),
    },
];

/// What the measured difference of an [`Ordering`] says about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The better row's rate is higher, with the interval of the difference above 0.
    Holds,
    /// Its interval holds 0: these episodes cannot tell the two rows apart.
    NotResolved,
    /// The worse row's rate is higher, with the interval of the difference below 0.
    Reversed,
}

impl Verdict {
    /// `holds`, `not resolved`, `reversed`.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::NotResolved => "not resolved",
            Verdict::Reversed => "reversed",
        }
    }

    /// The verdict of a difference's interval.
    pub fn of(interval: (f64, f64)) -> Self {
        if interval.0 > 0.0 {
            Verdict::Holds
        } else if interval.1 < 0.0 {
            Verdict::Reversed
        } else {
            Verdict::NotResolved
        }
    }
}

/// The difference of two success rates, `a` less `b` (independent samples), with Newcombe's
/// hybrid score 95 % interval (Newcombe 1998, "Interval estimation for the difference between
/// independent proportions", method 10: from the two Wilson intervals).
pub fn difference(a: Cell, b: Cell) -> (f64, (f64, f64)) {
    let (pa, pb) = (a.rate(), b.rate());
    let ((la, ua), (lb, ub)) = (a.ci95(), b.ci95());
    let d = pa - pb;
    let lo = d - ((pa - la).powi(2) + (ub - pb).powi(2)).sqrt();
    let hi = d + ((ua - pa).powi(2) + (pb - lb).powi(2)).sqrt();
    (d, (lo, hi))
}

/// One measured difference of an [`Ordering`]: over all episodes, or one difficulty.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// `overall`, or the difficulty's name.
    pub over: String,
    /// The two rows' cells: the paper's better, then its worse.
    pub cells: (Cell, Cell),
    /// better less worse, and its 95 % interval.
    pub difference: (f64, (f64, f64)),
    /// What that says.
    pub verdict: Verdict,
}

/// An [`Ordering`] checked against the rows of a report.
#[derive(Debug, Clone, PartialEq)]
pub struct Checked {
    /// The ordering.
    pub ordering: Ordering,
    /// Over all episodes, then by difficulty (where both rows count it).
    pub measured: Vec<Measured>,
    /// Where the overall verdict is not [`Verdict::Holds`]: the failure causes by how many
    /// more episodes the paper's better row failed of them than its worse row (largest
    /// first; causes counted equally left out).
    pub causes: Vec<(String, i64)>,
}

/// The `split_order` of an `astra eval --json` result (empty where it has none).
pub fn split_order(v: &Value) -> Vec<String> {
    v["split_order"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|n| n.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default()
}

/// The row's name, marked where it is flagged.
fn flagged(r: &Row) -> String {
    if r.flags.is_empty() {
        format!("`{}`", r.name)
    } else {
        format!("`{}` ⚠", r.name)
    }
}

/// The row's episodes per cell: one number, or the range where its cells differ.
fn per_cell(r: &Row) -> String {
    let lo = r.splits.iter().map(|(_, c)| c.episodes).min().unwrap_or(0);
    let hi = r.splits.iter().map(|(_, c)| c.episodes).max().unwrap_or(0);
    if lo == hi {
        lo.to_string()
    } else {
        format!("{lo}–{hi}")
    }
}

/// The most common value (the first of equally common ones), `None` of none.
fn most_common<T: PartialEq + Clone>(values: &[T]) -> Option<T> {
    let mut best: Option<(&T, usize)> = None;
    for v in values {
        let n = values.iter().filter(|w| *w == v).count();
        if best.is_none_or(|(_, m)| n > m) {
            best = Some((v, n));
        }
    }
    best.map(|(v, _)| v.clone())
}

/// A hash of what a suite's results depend on (its splits, tasks, limits, catalogue and
/// rolling resistance, as parsed), FNV-1a over their debug form, as 16 hex digits: results
/// carry it so that a table can tell two versions of the same suite file apart.
pub fn suite_hash(suite: &crate::Suite) -> String {
    // The catalogue's content, not the path it was read from.
    let text = format!(
        "{:?}{:?}{}{}{:?}{:?}",
        suite.splits,
        suite.tasks,
        suite.max_decision_steps,
        suite.time_limit_s,
        suite.catalogue.objects,
        suite.catalogue.containers
    );
    let mut h = fnv1a(FNV_OFFSET, text.as_bytes());
    // Only when set, so that the suites without it keep the hashes of results written before
    // it existed.
    if let Some(b) = suite.rolling_resistance {
        h = fnv1a(h, format!("rolling_resistance={b:?}").as_bytes());
    }
    if suite.raise_grasps {
        h = fnv1a(h, b"raise_grasps=true");
    }
    if suite.collision_model != crate::suite::CollisionModel::Capsules {
        h = fnv1a(
            h,
            format!("collision_model={}", suite.collision_model.name()).as_bytes(),
        );
    }
    format!("{h:016x}")
}

/// The FNV-1a offset basis: where a hash of [`fnv1a`] starts.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// The 64-bit FNV-1a hash `h` continued over `bytes` (start from [`FNV_OFFSET`]): stable
/// across versions and platforms, for the hashes result files carry.
pub fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(seed: u64, episodes: u64, successes: [u64; 2], hash: &str) -> Value {
        json!({
            "policy": "astra",
            "suite": "scenarios/suites/eval.toml",
            "suite_hash": hash,
            "seed": seed,
            "miss_first": 0,
            "split_order": ["seen_0", "unseen_all"],
            "splits": {
                "seen_0": {"episodes": episodes, "successes": successes[0]},
                "unseen_all": {"episodes": episodes, "successes": successes[1]},
            },
            "overall": {
                "episodes": 2 * episodes,
                "successes": successes[0] + successes[1],
                "regrasps": 10,
                "failures": {"wrong_object": 2 * episodes - successes[0] - successes[1]},
                "difficulty": {"easy": {"episodes": episodes, "successes": successes[0]}},
            },
        })
    }

    fn row(name: &str, v: &Value) -> Row {
        Row::from_json(name, Path::new(name), v).unwrap()
    }

    #[test]
    fn rows_read_their_cells_and_the_odd_ones_are_flagged() {
        let report = Report::from_rows(vec![
            row("a", &result(1, 200, [180, 20], "h1")),
            row("b", &result(1, 200, [150, 0], "h1")),
            row("c", &result(1, 100, [90, 10], "h1")),
            row("d", &result(7, 200, [190, 30], "h2")),
        ]);
        assert_eq!(report.splits, ["seen_0", "unseen_all"]);
        let a = &report.rows[0];
        assert_eq!(
            a.split("seen_0"),
            Some(Cell {
                episodes: 200,
                successes: 180
            })
        );
        assert!((a.split("seen_0").unwrap().rate() - 0.9).abs() < 1e-12);
        assert_eq!(a.overall.successes, 200);
        assert!(a.flags.is_empty() && report.rows[1].flags.is_empty());
        assert_eq!(report.rows[2].flags.len(), 1, "{:?}", report.rows[2].flags);
        assert!(report.rows[2].flags[0].contains("seen_0 100"));
        let d = report.rows[3].flags.join("; ");
        assert!(
            d.contains("another version") && d.contains("another seed: 7"),
            "{d}"
        );
        // Where no result records its simulator, none is flagged for it; where some do, the
        // others are flagged as unrecorded and another than the most common one as such.
        assert!(!d.contains("simulator"), "{d}");
        let with_sim = |name: &str, sim: Option<&str>| {
            let mut v = result(1, 200, [180, 20], "h1");
            if let Some(s) = sim {
                v["simulator"] = json!(s);
            }
            row(name, &v)
        };
        let now = "rolling_resistance=0.001 robot_without_margin=true";
        let then = "rolling_resistance=0 robot_without_margin=false";
        let sims = Report::from_rows(vec![
            with_sim("e", Some(now)),
            with_sim("f", Some(now)),
            with_sim("g", Some(then)),
            with_sim("h", None),
        ]);
        assert!(sims.rows[0].flags.is_empty() && sims.rows[1].flags.is_empty());
        assert_eq!(sims.rows[2].flags, [format!("another simulator: {then}")]);
        assert_eq!(sims.rows[3].flags.len(), 1);
        assert!(sims.rows[3].flags[0].starts_with("simulator not recorded"));
        let md = report.markdown();
        // 180 of 200: 90.0 % (85.1-93.4 by Wilson).
        let (lo, hi) = wilson(180, 200);
        let cell = format!("90.0 ({:.1}–{:.1})", 100.0 * lo, 100.0 * hi);
        assert!(md.contains(&format!("| `a` | {cell} |")), "{md}");
        assert!(md.contains("| `c` ⚠ |"), "{md}");
        assert!(
            md.contains("| `b` | 0.03 | 250 |"),
            "regrasps and wrong_object of b: {md}"
        );
        let j = report.json();
        assert_eq!(j["rows"][3]["splits"]["seen_0"]["successes"], 190);
        assert_eq!(j["rows"][0]["difficulty"]["easy"]["episodes"], 200);
    }

    /// The speed table: the quantiles of each row's histogram, wall time per episode, the
    /// architecture where the result names it, "-" where it has no decisions timed.
    #[test]
    fn the_speed_table_reads_each_rows_decision_times() {
        let mut timed = result(1, 200, [180, 20], "h1");
        let mut tally = crate::eval::Tally::default();
        let mut latency = Latency::default();
        for ms in 1..=100 {
            latency.add(f64::from(ms) * 1e-3);
        }
        tally.latency = latency.clone();
        timed["overall"]["decision_latency"] =
            crate::results::tally_json(&tally)["decision_latency"].clone();
        timed["overall"]["wall_time_s"] = json!(1200.0);
        timed["model"] = json!({"attention": "causal", "decoding": "autoregressive",
            "passes_per_decision": 7, "layers": 4, "width": 128, "parameters": 1_250_000});
        let report = Report::from_rows(vec![
            row("a", &timed),
            row("b", &result(1, 200, [150, 0], "h1")),
        ]);
        let a = &report.rows[0];
        assert_eq!(a.latency, latency);
        let md = report.markdown();
        let ms = |q: f64| format!("{:.2}", 1e3 * latency.quantile(q).expect("some"));
        // 400 episodes in 1200 s of episode time: 3 s each.
        let want = format!(
            "| `a` | 100 | {} | {} | 3.00 | 7 | causal attention, autoregressive decoding, 4 x 128, 1.25M parameters |",
            ms(0.5),
            ms(0.95)
        );
        assert!(md.contains(&want), "{want} in {md}");
        assert!(md.contains("| `b` | 0 | - | - |"), "{md}");
        let j = report.json();
        assert!(
            (j["rows"][0]["decision_ms_p95"].as_f64().unwrap() - 95.0).abs()
                <= 95.0 * Latency::RESOLUTION
        );
        assert_eq!(j["rows"][0]["model"]["passes_per_decision"], 7);
        assert_eq!(j["rows"][1]["decision_ms_p50"], Value::Null);
        let mut bad = timed.clone();
        bad["model"] = json!({"attention": 3});
        let e = Row::from_json("x", Path::new("x.json"), &bad).expect_err("bad model");
        assert!(e.to_string().contains("`model`"), "{e}");
    }

    #[test]
    fn the_difference_interval_is_newcombes() {
        // Newcombe (1998), Table II, method 10 (hybrid score): 56/70 - 48/80 and 9/10 - 3/10.
        let c = |successes, episodes| Cell {
            episodes,
            successes,
        };
        let (d, (lo, hi)) = difference(c(56, 70), c(48, 80));
        assert!((d - 0.2).abs() < 1e-12);
        assert!(
            (lo - 0.0524).abs() < 1e-4 && (hi - 0.3339).abs() < 1e-4,
            "{lo} {hi}"
        );
        let (_, (lo, hi)) = difference(c(9, 10), c(3, 10));
        assert!(
            (lo - 0.1705).abs() < 1e-4 && (hi - 0.8090).abs() < 1e-4,
            "{lo} {hi}"
        );
        // Antisymmetric: swapping the two mirrors the interval.
        let (d2, (lo2, hi2)) = difference(c(48, 80), c(56, 70));
        assert!((d2 + 0.2).abs() < 1e-12);
        assert!((lo2 + 0.3339).abs() < 1e-4 && (hi2 + 0.0524).abs() < 1e-4);
    }

    #[test]
    fn the_papers_orderings_are_checked_where_both_rows_are_there() {
        let with_failures = |mut v: Value, failures: Value| {
            v["overall"]["failures"] = failures;
            v
        };
        let report = Report::from_rows(vec![
            // 390/400 against astra's 300/400: holds.
            row("astra-cdl", &result(1, 200, [195, 195], "h")),
            row(
                "astra",
                &with_failures(
                    result(1, 200, [150, 150], "h"),
                    json!({"wrong_object": 60, "dropped": 40}),
                ),
            ),
            // 340/400 against astra's 300: reversed, by fewer wrong objects.
            row(
                "no-queries",
                &with_failures(
                    result(1, 200, [170, 170], "h"),
                    json!({"wrong_object": 20, "dropped": 40}),
                ),
            ),
            // 305/400 against astra's 300: not resolved.
            row("no-trajectory", &result(1, 200, [150, 155], "h")),
            row("expert", &result(1, 200, [200, 200], "h")),
        ]);
        let checked = report.orderings();
        let names: Vec<(&str, &str)> = checked
            .iter()
            .map(|c| (c.ordering.better, c.ordering.worse))
            .collect();
        // No gato row: the orderings against it are left out; the order is the paper's.
        assert_eq!(
            names,
            [
                ("astra-cdl", "astra"),
                ("astra", "no-trajectory"),
                ("astra", "no-queries")
            ]
        );
        let verdicts: Vec<Verdict> = checked.iter().map(|c| c.measured[0].verdict).collect();
        assert_eq!(
            verdicts,
            [Verdict::Holds, Verdict::NotResolved, Verdict::Reversed]
        );
        // The helper's difficulty (easy: seen_0's cell) is checked beside the whole.
        assert_eq!(checked[0].measured.len(), 2);
        assert_eq!(checked[0].measured[1].over, "easy");
        assert_eq!(checked[0].measured[0].cells.0.successes, 390);
        assert!((checked[0].measured[0].difference.0 - 0.225).abs() < 1e-12);
        // Where it holds no causes are listed; where it is reversed, what differs.
        assert!(checked[0].causes.is_empty());
        assert_eq!(checked[2].causes, [("wrong_object".to_string(), 40)]);
        let md = report.markdown();
        assert!(md.contains("The paper's orderings"), "{md}");
        assert!(md.contains("| `astra` > `no-queries` | action queries add success | overall | 300/400 vs 340/400 | -10.0"), "{md}");
        assert!(md.contains("**reversed**") && md.contains("**not resolved**"));
        // The paper's own easy difference for CDL: 93.83 - 91.33.
        assert!(md.contains("| +2.5 |"), "{md}");
        assert!(
            md.contains("- `astra` vs `no-queries` (reversed): wrong_object +40"),
            "{md}"
        );
        let j = report.json();
        assert_eq!(j["orderings"][2]["measured"][0]["verdict"], "reversed");
        assert_eq!(j["orderings"].as_array().map(Vec::len), Some(3));
        // Without the study's names, no orderings and no section.
        let other = Report::from_rows(vec![row("a", &result(1, 200, [180, 20], "h"))]);
        assert!(other.orderings().is_empty());
        assert!(!other.markdown().contains("The paper's orderings"));
    }

    #[test]
    fn bad_results_are_named_errors() {
        let mut v = result(1, 10, [11, 0], "h");
        let e = Row::from_json("x", Path::new("x.json"), &v).unwrap_err();
        assert!(
            e.to_string()
                .contains("x.json: `splits.seen_0`: 11 successes of 10"),
            "{e}"
        );
        v["splits"]["seen_0"] = json!({"episodes": "ten"});
        let e = Row::from_json("x", Path::new("x.json"), &v).unwrap_err();
        assert!(
            e.to_string()
                .contains("`splits.seen_0.episodes` is missing"),
            "{e}"
        );
        v["overall"]["difficulty"] = json!({"impossible": {}});
        v["splits"]["seen_0"] = json!({"episodes": 10, "successes": 1});
        let e = Row::from_json("x", Path::new("x.json"), &v).unwrap_err();
        assert!(e.to_string().contains("unknown level `impossible`"), "{e}");
        let dir = std::env::temp_dir().join(format!("astra-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("card.json"), "{\"name\": 1}").unwrap();
        assert!(matches!(Report::from_dir(&dir), Err(ReportError::Empty(_))));
        std::fs::write(dir.join("broken.json"), "{").unwrap();
        let e = Report::from_dir(&dir).unwrap_err().to_string();
        assert!(e.contains("broken.json: not JSON"), "{e}");
        std::fs::remove_file(dir.join("broken.json")).unwrap();
        std::fs::write(dir.join("r.json"), result(1, 10, [5, 5], "h").to_string()).unwrap();
        let r = Report::from_dir(&dir).unwrap();
        assert_eq!(r.rows.len(), 1);
        assert_eq!(r.skipped, [dir.join("card.json")]);
        let _ = std::fs::remove_dir_all(&dir);
        assert!(
            Report::from_dir(&dir)
                .unwrap_err()
                .to_string()
                .contains("cannot read")
        );
    }

    #[test]
    fn the_suite_hash_follows_the_content() {
        let a = crate::Suite::builtin_train();
        let mut b = a.clone();
        assert_eq!(suite_hash(&a), suite_hash(&b));
        b.source = "elsewhere/train.toml".into();
        b.catalogue.source = "elsewhere/catalogue.toml".into();
        assert_eq!(suite_hash(&a), suite_hash(&b), "not the paths");
        b.splits[0].distractors = [3, 4];
        assert_ne!(suite_hash(&a), suite_hash(&b));
    }
}
