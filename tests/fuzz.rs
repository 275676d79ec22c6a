//! Every parser of outside input fed mutated bytes (issue 18, part 1).
//!
//! Each target starts from the project's own valid files (the Panda's URDF and sidecar, the
//! scenes, catalogue, suites, vocabularies, policy configurations, a checkpoint, a dataset that
//! `astra generate` writes, a trajectory that `astra plan` writes, result files and a journal of
//! `astra eval`, `--q` and `--pose` strings) and applies one to four mutations drawn from a seeded ChaCha
//! generator: bit flips, interesting bytes, inserted bytes or format tokens (huge numbers,
//! NaN/inf, `/dev/zero` as a path, brackets), deleted ranges, truncation, splices of another
//! seed, duplicated chunks, numbers replaced, deep nesting, an array where a scalar was and
//! back. Every input must:
//! - not panic;
//! - finish within [`MAX_SECONDS`] (timed twice when the first run is slower: once can be a
//!   loaded machine; a watchdog aborts the process, naming the target, after
//!   [`HANG_SECONDS`]);
//! - not allocate more than [`MAX_EXTRA_BYTES`] beyond what was allocated before it, and never
//!   ask for one block of more than [`MAX_REQUEST`] (the counting allocator of this test binary
//!   refuses it, which aborts: the input file is left in the scratch folder);
//! - when it is refused, be refused with an error that names the file it came from (strings
//!   from the command line: any non-empty message).
//!
//! The engine is this file's: a random-input engine (ChaCha8, fixed seeds) with format-aware
//! mutations, no coverage feedback; the long run grows its corpus with every input that gives
//! an error message not seen before (digits ignored), a cheap stand-in for coverage, and with
//! one in five of the inputs that parse (valid variants, to go deeper than the seeds).
//! - `cargo test --test fuzz`: a short run of every target (a few hundred inputs each, fixed
//!   seed), plus every input kept in `tests/fuzz-regressions/` (inputs that once crashed).
//! - `ASTRA_FUZZ_EXECS=1000000 cargo test --release --test fuzz -- --ignored --nocapture`:
//!   the long run (`ASTRA_FUZZ_TARGETS=urdf,scene` for some targets only, `ASTRA_FUZZ_SEED`),
//!   a table of executions, failures and corpus sizes; failing inputs are written to
//!   `target/fuzz-failures/` (BENCHMARKS.md "Fuzzing").

use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::BTreeSet;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use astra_mpc::control::Scene;
use astra_mpc::control::pose;
use astra_mpc::control::sampled::SampledTrajectory;
use astra_mpc::policy::{Config, Vocabulary, checkpoint, data::Dataset};
use astra_mpc::robots::{LoadOptions, RobotModel, SidecarSource};
use astra_mpc::scenarios::{Catalogue, Suite, Tokenizer, episode::RUNNER, results};

/// An input must be parsed (or refused) within this many seconds.
const MAX_SECONDS: f64 = 1.0;
/// An input running this long is a hang: the process aborts.
const HANG_SECONDS: u64 = 30;
/// The most one input may allocate beyond what was allocated before it.
const MAX_EXTRA_BYTES: usize = 512 << 20;
/// The largest single allocation the test binary grants.
const MAX_REQUEST: usize = 1 << 30;

// ---------------------------------------------------------------------------------------------
// The counting allocator.

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(size: usize) {
    let now = CURRENT.fetch_add(size, Ordering::Relaxed) + size;
    PEAK.fetch_max(now, Ordering::Relaxed);
}

// SAFETY: every call is forwarded to the system allocator with the same layout; the counters
// are only statistics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_REQUEST {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's layout, unchanged.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_REQUEST {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's layout, unchanged.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator with this layout.
        unsafe { System.dealloc(ptr, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > MAX_REQUEST {
            return std::ptr::null_mut();
        }
        // SAFETY: `ptr` came from this allocator with `layout`.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
            grew(new_size);
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

// ---------------------------------------------------------------------------------------------
// The mutator.

/// Format tokens worth inserting: numbers at the edges, paths that never end, brackets.
const TOKENS: &[&str] = &[
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e309",
    "-1e309",
    "1e-320",
    "18446744073709551616",
    "9223372036854775807",
    "4294967296",
    "-1",
    "-0",
    "0",
    "1e9",
    "99999999999",
    "0x7f",
    "[]",
    "{}",
    "[[]]",
    "\"\"",
    "null",
    "true",
    "=",
    ",",
    ":",
    "\n",
    "[",
    "]",
    "{",
    "}",
    "\"",
    "'",
    "#",
    "<",
    ">",
    "/>",
    "</robot>",
    "<link name=\"x\"/>",
    "<joint name=\"j\" type=\"revolute\">",
    "<mesh filename=\"/dev/zero\"/>",
    "/dev/zero",
    "../../../../dev/zero",
    "[[task]]\n",
    "[[split]]\n",
    "include = [\"/dev/zero\"]\n",
    "catalogue = \"/dev/zero\"\n",
    "\u{0}",
    "\u{feff}",
    "ü",
    "\u{10ffff}",
];

/// Bytes worth writing over another.
const BYTES: &[u8] = b"\0\xff\x7f\x80\"'[]{}<>=,:.-+eE0129\n\r\t ";

fn pick<'a, T>(rng: &mut ChaCha8Rng, xs: &'a [T]) -> &'a T {
    &xs[rng.random_range(0..xs.len())]
}

/// A position in `len` bytes (`head`: most positions in the first `head` bytes, for binary
/// files whose structure is at the start).
fn position(rng: &mut ChaCha8Rng, len: usize, head: Option<usize>) -> usize {
    match head {
        Some(h) if rng.random_bool(0.9) => rng.random_range(0..=h.min(len)),
        _ => rng.random_range(0..=len),
    }
}

/// The span of the digits (with sign, point and exponent) around `at`, if there is one.
fn number_at(bytes: &[u8], at: usize) -> Option<(usize, usize)> {
    let is_num = |b: u8| b.is_ascii_digit() || b == b'.' || b == b'-' || b == b'e' || b == b'+';
    let at = (at..bytes.len()).find(|&i| bytes[i].is_ascii_digit())?;
    let mut a = at;
    while a > 0 && is_num(bytes[a - 1]) {
        a -= 1;
    }
    let mut b = at;
    while b < bytes.len() && is_num(bytes[b]) {
        b += 1;
    }
    Some((a, b))
}

/// `input` with one to four mutations; `others` for splices.
fn mutate(input: &[u8], others: &[Vec<u8>], rng: &mut ChaCha8Rng, head: Option<usize>) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        let len = v.len();
        let at = position(rng, len, head);
        match rng.random_range(0..11) {
            0 if len > 0 => {
                let i = at.min(len - 1);
                v[i] ^= 1 << rng.random_range(0..8);
            }
            1 if len > 0 => {
                let i = at.min(len - 1);
                v[i] = *pick(rng, BYTES);
            }
            2 => {
                let n = rng.random_range(1..=8);
                let bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                v.splice(at..at, bytes);
            }
            3 => {
                let t = pick(rng, TOKENS).as_bytes().to_vec();
                v.splice(at..at, t);
            }
            4 => {
                let end = (at + rng.random_range(1..=64)).min(len);
                v.drain(at..end);
            }
            5 => v.truncate(at),
            6 if !others.is_empty() => {
                let o = pick(rng, others);
                if !o.is_empty() {
                    let a = rng.random_range(0..o.len());
                    let b = (a + rng.random_range(1..=256)).min(o.len());
                    v.splice(at..at, o[a..b].iter().copied());
                }
            }
            7 if len > 0 => {
                let a = rng.random_range(0..len);
                let b = (a + rng.random_range(1..=128)).min(len);
                let chunk = v[a..b].to_vec();
                v.splice(at..at, chunk);
            }
            8 => {
                if let Some((a, b)) = number_at(&v, at) {
                    let t = pick(rng, TOKENS).as_bytes().to_vec();
                    let t = if rng.random_bool(0.5) {
                        t
                    } else {
                        pick(
                            rng,
                            &["1e308", "-1e308", "1e-308", "0", "-0.0", "1e20", "65536"],
                        )
                        .as_bytes()
                        .to_vec()
                    };
                    v.splice(a..b, t);
                }
            }
            9 => {
                let depth = rng.random_range(1..=20_000);
                let (open, close) = *pick(
                    rng,
                    &[
                        ("[", "]"),
                        ("{", "}"),
                        ("<a>", "</a>"),
                        ("[a.", "]"),
                        ("(", ")"),
                    ],
                );
                let mut nest = open.repeat(depth);
                if rng.random_bool(0.5) {
                    nest.push_str(&close.repeat(depth));
                }
                v.splice(at..at, nest.into_bytes());
            }
            _ => {
                // Wrong shapes: an array where a number was, or a number where an array was.
                if rng.random_bool(0.5) {
                    if let Some((a, b)) = number_at(&v, at) {
                        let inner = v[a..b].to_vec();
                        let mut arr = b"[".to_vec();
                        arr.extend(&inner);
                        arr.extend(b", ");
                        arr.extend(&inner);
                        arr.push(b']');
                        v.splice(a..b, arr);
                    }
                } else if let Some(a) = (at..len).find(|&i| v[i] == b'[')
                    && let Some(b) = (a..len).find(|&i| v[i] == b']')
                {
                    v.splice(a..=b, b"7".iter().copied());
                }
            }
        }
    }
    v
}

// ---------------------------------------------------------------------------------------------
// The targets.

type Run = Box<dyn Fn(&[u8]) -> Result<(), String> + Send + Sync>;

struct Target {
    name: &'static str,
    /// Valid inputs to start from.
    seeds: Vec<Vec<u8>>,
    /// Parses an input; `Err` is the error's message.
    run: Run,
    /// What every error must contain (the file's name), if anything.
    names: Option<String>,
    /// Where the structure of a binary input is (its first bytes).
    head: Option<usize>,
    /// Inputs of the short run.
    short: usize,
}

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn read(rel: &str) -> Vec<u8> {
    std::fs::read(repo(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

fn text(bytes: &[u8]) -> Option<&str> {
    std::str::from_utf8(bytes).ok()
}

fn astra(args: &[&str]) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_astra"))
        .args(args)
        .output()
        .expect("run astra");
    assert!(
        out.status.success(),
        "astra {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A file-based target: each input is written to `dir/file` and `load` reads that path.
fn file_target(
    name: &'static str,
    dir: &Path,
    file: &str,
    seeds: Vec<Vec<u8>>,
    short: usize,
    load: impl Fn(&Path) -> Result<(), String> + Send + Sync + 'static,
) -> Target {
    let dir = dir.join(name);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    let path = dir.join(file);
    Target {
        name,
        seeds,
        names: Some(file.to_string()),
        head: None,
        short,
        run: Box::new(move |bytes| {
            write(&path, bytes);
            load(&path)
        }),
    }
}

/// An error's message.
fn e(x: &dyn std::fmt::Display) -> String {
    x.to_string()
}

/// Every target, with its fixtures under `dir`.
fn targets(dir: &Path) -> Vec<Target> {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).expect("scratch folder");
    let mut ts = Vec::new();

    ts.push(file_target(
        "urdf",
        dir,
        "fuzz-input.urdf",
        vec![read("robots/franka_panda/panda.urdf")],
        150,
        |p| {
            let o = LoadOptions {
                sidecar: SidecarSource::None,
                ..Default::default()
            };
            RobotModel::from_urdf_file_with(p, &o)
                .map(drop)
                .map_err(|x| e(&x))
        },
    ));
    ts.push(file_target(
        "sidecar",
        dir,
        "fuzz-input.toml",
        vec![read("robots/franka_panda/panda.toml")],
        150,
        |p| {
            let o = LoadOptions {
                sidecar: SidecarSource::File(p.to_path_buf()),
                ..Default::default()
            };
            RobotModel::from_urdf_file_with(repo("robots/franka_panda/panda.urdf"), &o)
                .map(drop)
                .map_err(|x| e(&x))
        },
    ));
    let scenes = ["tabletop", "clutter", "shelf", "wall"]
        .map(|s| read(&format!("scenarios/scenes/{s}.toml")))
        .to_vec();
    ts.push(file_target(
        "scene",
        dir,
        "fuzz-input.toml",
        scenes,
        400,
        |p| Scene::from_file(p).map(drop).map_err(|x| e(&x)),
    ));
    ts.push(file_target(
        "catalogue",
        dir,
        "fuzz-input.toml",
        vec![read("scenarios/catalogue.toml")],
        400,
        |p| Catalogue::from_file(p).map(drop).map_err(|x| e(&x)),
    ));
    let suites = ["train", "eval", "disturbed"]
        .map(|s| read(&format!("scenarios/suites/{s}.toml")))
        .to_vec();
    ts.push(file_target(
        "suite",
        dir,
        "fuzz-input.toml",
        suites,
        300,
        |p| Suite::from_file(p).map(drop).map_err(|x| e(&x)),
    ));
    // The evaluation suites include the training suite.
    write(
        &dir.join("suite/train.toml"),
        &read("scenarios/suites/train.toml"),
    );
    ts.push(file_target(
        "vocabulary",
        dir,
        "fuzz-input.txt",
        vec![read("scenarios/vocab.txt")],
        400,
        |p| Tokenizer::from_file(p).map(drop).map_err(|x| e(&x)),
    ));
    ts.push(file_target(
        "policy_vocabulary",
        dir,
        "vocab.txt",
        vec![read("policy/checkpoints/astra-small/vocab.txt")],
        400,
        |p| {
            let d = p.parent().unwrap_or(Path::new("."));
            Vocabulary::read(d).map(drop).map_err(|x| e(&x))
        },
    ));
    let configs: Vec<Vec<u8>> = ["tiny", "astra-small", "astra-small-binned-fresh"]
        .iter()
        .map(|c| read(&format!("policy/configs/{c}.toml")))
        .collect();
    ts.push(file_target(
        "config_toml",
        dir,
        "fuzz-input.toml",
        configs,
        400,
        |p| Config::load(p).map(drop).map_err(|x| e(&x)),
    ));
    ts.push(file_target(
        "config_json",
        dir,
        "fuzz-input.json",
        vec![read("policy/checkpoints/astra-small/config.json")],
        400,
        |p| Config::load(p).map(drop).map_err(|x| e(&x)),
    ));

    // A checkpoint: its weights, then its configuration, mutated.
    let ckpt = |name: &str| {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).expect("scratch folder");
        for f in ["config.json", "model.safetensors", "vocab.txt"] {
            write(
                &d.join(f),
                &read(&format!("policy/checkpoints/astra-small/{f}")),
            );
        }
        d
    };
    let d = ckpt("checkpoint");
    ts.push(Target {
        name: "checkpoint",
        seeds: vec![read("policy/checkpoints/astra-small/model.safetensors")],
        names: Some("model.safetensors".into()),
        head: Some(4096),
        short: 40,
        run: Box::new(move |bytes| {
            write(&d.join("model.safetensors"), bytes);
            checkpoint::load(&d, &astra_mpc::policy::device())
                .map(drop)
                .map_err(|x| e(&x))
        }),
    });
    let d = ckpt("checkpoint_config");
    ts.push(Target {
        name: "checkpoint_config",
        seeds: vec![read("policy/checkpoints/astra-small/config.json")],
        names: Some("config.json".into()),
        head: None,
        short: 60,
        run: Box::new(move |bytes| {
            write(&d.join("config.json"), bytes);
            checkpoint::load(&d, &astra_mpc::policy::device())
                .map(drop)
                .map_err(|x| e(&x))
        }),
    });

    // A dataset as `astra generate` writes it: its header, then an episode, mutated.
    let ds = dir.join("dataset-seed");
    let ds_s = ds.display().to_string();
    astra(&[
        "generate",
        "--suite",
        &repo("scenarios/suites/train.toml").display().to_string(),
        "--episodes",
        "2",
        "--out",
        &ds_s,
        "--seed",
        "0",
    ]);
    let model = Config::load(&repo("policy/configs/astra-small-binned.toml"))
        .expect("the shipped configuration")
        .model;
    for (name, file) in [
        ("dataset", "dataset.json"),
        ("episode", "episodes/000000.json"),
    ] {
        let d = dir.join(name);
        std::fs::create_dir_all(d.join("episodes")).expect("scratch folder");
        for f in [
            "dataset.json",
            "vocab.txt",
            "episodes/000000.json",
            "episodes/000001.json",
        ] {
            let src = ds.join(f);
            if src.is_file() {
                std::fs::copy(&src, d.join(f)).expect("copy the dataset");
            }
        }
        let seed = std::fs::read(d.join(file)).expect("the dataset's file");
        let model = model.clone();
        let path = d.join(file);
        ts.push(Target {
            name,
            seeds: vec![seed],
            names: Some(
                Path::new(file)
                    .file_name()
                    .map_or(String::new(), |f| f.to_string_lossy().into_owned()),
            ),
            head: None,
            short: 60,
            run: Box::new(move |bytes| {
                write(&path, bytes);
                Dataset::load(&d, &model, 0).map(drop).map_err(|x| e(&x))
            }),
        });
    }

    // A trajectory as `astra plan --out` writes it.
    let traj = dir.join("plan-seed.json");
    astra(&[
        "plan",
        "--scene",
        &repo("scenarios/scenes/tabletop.toml").display().to_string(),
        "--goal-pose",
        "0.45,-0.2,0.2,1,0,0,0",
        "--out",
        &traj.display().to_string(),
    ]);
    ts.push(file_target(
        "trajectory",
        dir,
        "fuzz-input.json",
        vec![std::fs::read(&traj).expect("the planned trajectory")],
        150,
        |p| SampledTrajectory::read(p).map(drop).map_err(|x| e(&x)),
    ));

    // Result files of `astra eval --json`, merged.
    let evals: Vec<Vec<u8>> = [
        "astra-small-eval",
        "astra-small-recovery",
        "expert-disturbed",
    ]
    .iter()
    .map(|f| read(&format!("scenarios/results/{f}.json")))
    .collect();
    ts.push(Target {
        name: "eval_results",
        seeds: evals,
        names: Some("fuzz-input.json".into()),
        head: None,
        short: 400,
        run: Box::new(|bytes| {
            let Some(t) = text(bytes) else {
                return Ok(()); // the CLI's read_to_string refuses it, naming the file
            };
            results::EvalReport::merge(&[("fuzz-input.json".into(), t.to_string())], RUNNER)
                .map(drop)
                .map_err(|x| e(&x))
        }),
    });

    // An evaluation's journal (`astra eval --journal`), reopened.
    let jdir = dir.join("journal");
    std::fs::create_dir_all(&jdir).expect("scratch folder");
    let jpath = jdir.join("journal.jsonl");
    let header = serde_json::json!({"policy": "expert", "seed": 3});
    {
        let seed_path = jdir.join("seed.jsonl");
        let j = results::Journal::open(&seed_path, &header).expect("a new journal");
        let mut t = astra_mpc::scenarios::eval::Tally {
            episodes: 1,
            successes: 1,
            sim_time_s: 12.5,
            ..Default::default()
        };
        j.record("seen_0", 0, &t, None).expect("journal line");
        t.successes = 0;
        j.record("seen_0", 3, &t, Some(&serde_json::json!({"index": 3})))
            .expect("journal line");
    }
    ts.push(Target {
        name: "journal",
        seeds: vec![std::fs::read(jdir.join("seed.jsonl")).expect("the journal")],
        names: Some("journal.jsonl".into()),
        head: None,
        short: 300,
        run: Box::new(move |bytes| {
            write(&jpath, bytes);
            results::Journal::open(&jpath, &header)
                .map(drop)
                .map_err(|x| e(&x))
        }),
    });

    // Strings from the command line and lines of --pose-file / --q-file.
    let panda = astra_mpc::robots::panda();
    ts.push(Target {
        name: "q_string",
        seeds: [
            "ready",
            "0, -0.5, 0, -2, 0, 1.5, 0.8",
            "[0, 0, 0, -1.5, 0, 1.5, 0, 0.04]",
        ]
        .map(|s| s.as_bytes().to_vec())
        .to_vec(),
        names: None,
        head: None,
        short: 2000,
        run: Box::new(move |bytes| {
            let t = text(bytes).ok_or("not UTF-8")?;
            panda.parse_configuration(t).map(drop).map_err(|x| e(&x))
        }),
    });
    ts.push(Target {
        name: "pose_string",
        seeds: ["0.45,-0.2,0.2,1,0,0,0", "0.5, 0, 0.3, 0, 0.7071, 0, 0.7071"]
            .map(|s| s.as_bytes().to_vec())
            .to_vec(),
        names: None,
        head: None,
        short: 2000,
        run: Box::new(|bytes| {
            let t = text(bytes).ok_or("not UTF-8")?;
            pose::parse(t).map(drop).map_err(|x| e(&x))
        }),
    });
    ts.push(Target {
        name: "pose_line",
        seeds: vec![
            br#"{"position": [0.45, -0.2, 0.2], "quaternion_xyzw": [1, 0, 0, 0]}"#.to_vec(),
        ],
        names: None,
        head: None,
        short: 2000,
        run: Box::new(|bytes| {
            let t = text(bytes).ok_or("not UTF-8")?;
            pose::parse_json(t).map(drop).map_err(|x| e(&x))
        }),
    });
    ts
}

// ---------------------------------------------------------------------------------------------
// The driver.

/// What went wrong with one input.
#[derive(Debug)]
enum Failure {
    Panic(String),
    Slow(f64),
    Memory(usize),
    Unnamed(String),
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Panic(m) => write!(f, "panicked: {m}"),
            Failure::Slow(s) => write!(f, "took {s:.2} s (at most {MAX_SECONDS} s)"),
            Failure::Memory(b) => {
                write!(f, "allocated {} MiB beyond what it started with", b >> 20)
            }
            Failure::Unnamed(m) => write!(f, "an error that does not name the file: {m}"),
        }
    }
}

static PANIC: Mutex<Option<String>> = Mutex::new(None);
/// The tests of this file run one at a time: the allocator's counters are the process's.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
static RUNNING: AtomicBool = AtomicBool::new(false);
static STARTED_MS: AtomicU64 = AtomicU64::new(0);
static WHAT: Mutex<String> = Mutex::new(String::new());

fn epoch_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// Starts the watchdog (once): an input that runs for [`HANG_SECONDS`] aborts the process.
fn watchdog() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !RUNNING.load(Ordering::Relaxed) {
                return default(info);
            }
            let at = info
                .location()
                .map_or(String::new(), |l| format!(" at {}:{}", l.file(), l.line()));
            let msg = info
                .payload()
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| info.payload().downcast_ref::<String>().cloned())
                .unwrap_or_default();
            if let Ok(mut p) = PANIC.lock() {
                *p = Some(format!("{msg}{at}"));
            }
        }));
        std::thread::spawn(|| {
            loop {
                std::thread::sleep(Duration::from_millis(500));
                let started = STARTED_MS.load(Ordering::Relaxed);
                if RUNNING.load(Ordering::Relaxed)
                    && epoch_ms().saturating_sub(started) > HANG_SECONDS * 1000
                {
                    let what = WHAT.lock().map(|w| w.clone()).unwrap_or_default();
                    eprintln!("fuzz: {what} ran for over {HANG_SECONDS} s: a hang");
                    std::process::abort();
                }
            }
        });
    });
}

/// Runs one input through `t`.
fn exec(t: &Target, input: &[u8]) -> Result<Option<String>, Failure> {
    let before = CURRENT.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    STARTED_MS.store(epoch_ms(), Ordering::Relaxed);
    RUNNING.store(true, Ordering::Relaxed);
    let start = Instant::now();
    let r = std::panic::catch_unwind(AssertUnwindSafe(|| (t.run)(input)));
    let secs = start.elapsed().as_secs_f64();
    RUNNING.store(false, Ordering::Relaxed);
    let extra = PEAK.load(Ordering::Relaxed).saturating_sub(before);
    let r = match r {
        Err(_) => {
            let msg = PANIC
                .lock()
                .ok()
                .and_then(|mut p| p.take())
                .unwrap_or_default();
            return Err(Failure::Panic(msg));
        }
        Ok(r) => r,
    };
    if secs > MAX_SECONDS {
        // A slow input is slow twice; once may be the machine (a loaded core, a low priority).
        STARTED_MS.store(epoch_ms(), Ordering::Relaxed);
        RUNNING.store(true, Ordering::Relaxed);
        let again = Instant::now();
        let _ = std::panic::catch_unwind(AssertUnwindSafe(|| (t.run)(input)));
        let secs = secs.min(again.elapsed().as_secs_f64());
        RUNNING.store(false, Ordering::Relaxed);
        if secs > MAX_SECONDS {
            return Err(Failure::Slow(secs));
        }
    }
    if extra > MAX_EXTRA_BYTES {
        return Err(Failure::Memory(extra));
    }
    match r {
        Ok(()) => Ok(None),
        Err(m) => {
            let named = match &t.names {
                Some(n) => m.contains(n.as_str()),
                None => !m.trim().is_empty(),
            };
            if named {
                Ok(Some(m))
            } else {
                Err(Failure::Unnamed(m))
            }
        }
    }
}

/// The shape of an error message (digits dropped, at most 100 characters): new shapes grow
/// the long run's corpus.
fn shape(m: &str) -> String {
    m.chars()
        .filter(|c| !c.is_ascii_digit())
        .take(100)
        .collect()
}

/// Statistics of a run of one target.
struct Stats {
    execs: usize,
    accepted: usize,
    failures: Vec<(Failure, Vec<u8>)>,
    corpus: usize,
    secs: f64,
}

fn fuzz(t: &Target, execs: usize, seed: u64, grow: bool) -> Stats {
    watchdog();
    if let Ok(mut w) = WHAT.lock() {
        *w = format!("target {}", t.name);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut corpus = t.seeds.clone();
    let mut shapes = BTreeSet::new();
    let mut stats = Stats {
        execs: 0,
        accepted: 0,
        failures: Vec::new(),
        corpus: 0,
        secs: 0.0,
    };
    let start = Instant::now();
    // The seeds themselves must parse.
    for s in &t.seeds {
        match exec(t, s) {
            Ok(None) => {}
            other => panic!("{}: a seed input does not parse: {other:?}", t.name),
        }
    }
    for _ in 0..execs {
        // Half the inputs start from a seed: a corpus full of broken inputs would breed only
        // broken ones.
        let base = if rng.random_bool(0.5) {
            t.seeds[rng.random_range(0..t.seeds.len())].clone()
        } else {
            corpus[rng.random_range(0..corpus.len())].clone()
        };
        let input = mutate(&base, &corpus, &mut rng, t.head);
        stats.execs += 1;
        match exec(t, &input) {
            Ok(None) => {
                stats.accepted += 1;
                // A valid variant is a new place to start from: deeper than the seeds.
                if grow && corpus.len() < 2000 && rng.random_bool(0.2) {
                    corpus.push(input);
                }
            }
            Ok(Some(m)) => {
                if grow && corpus.len() < 2000 && shapes.insert(shape(&m)) {
                    corpus.push(input);
                }
            }
            Err(f) => {
                if stats.failures.len() < 50 {
                    stats.failures.push((f, input));
                }
            }
        }
    }
    stats.corpus = corpus.len();
    stats.secs = start.elapsed().as_secs_f64();
    stats
}

fn report(t: &Target, s: &Stats) -> String {
    let mut out = String::new();
    for (f, input) in s.failures.iter().take(5) {
        let shown: String = String::from_utf8_lossy(&input[..input.len().min(300)]).into();
        out.push_str(&format!(
            "  {}: {f}\n    input (first 300 bytes): {shown:?}\n",
            t.name
        ));
    }
    out
}

/// The inputs kept because they once failed: `tests/fuzz-regressions/TARGET-*.bin`.
fn regressions(name: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = repo("tests/fuzz-regressions");
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(&dir) {
        for e in entries.flatten() {
            let p = e.path();
            let f = p
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default();
            if f.starts_with(&format!("{name}-"))
                && f.ends_with(".bin")
                && let Ok(b) = std::fs::read(&p)
            {
                out.push((p, b));
            }
        }
    }
    out.sort();
    out
}

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("astra-fuzz-{name}-{}", std::process::id()))
}

/// The short run: every target, a few hundred inputs each from a fixed seed, and the kept
/// regression inputs. One test, so the counting allocator sees one input at a time.
#[test]
fn every_parser_survives_mutated_input() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("short");
    let ts = targets(&dir);
    let mut problems = String::new();
    for t in &ts {
        for (p, input) in regressions(t.name) {
            if let Err(f) = exec(t, &input) {
                problems.push_str(&format!("  {}: regression {}: {f}\n", t.name, p.display()));
            }
        }
        let s = fuzz(t, t.short, 0x5EED ^ t.name.len() as u64, false);
        assert_eq!(s.execs, t.short);
        problems.push_str(&report(t, &s));
        eprintln!(
            "fuzz {:<18} {:>5} inputs, {:>5} accepted, {} failures, {:.1} s",
            t.name,
            s.execs,
            s.accepted,
            s.failures.len(),
            s.secs
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        problems.is_empty(),
        "inputs that broke a parser:\n{problems}"
    );
}

/// The harness itself: the mutator changes inputs and is deterministic by seed; a target that
/// panics, a slow one and one whose error does not name the file are caught.
#[test]
fn the_harness_catches_what_it_promises_to() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let seed = b"[a]\nx = 1.5\nname = \"n\"\n".to_vec();
    let mut a = ChaCha8Rng::seed_from_u64(1);
    let mut b = ChaCha8Rng::seed_from_u64(1);
    let ma: Vec<Vec<u8>> = (0..50).map(|_| mutate(&seed, &[], &mut a, None)).collect();
    let mb: Vec<Vec<u8>> = (0..50).map(|_| mutate(&seed, &[], &mut b, None)).collect();
    assert_eq!(ma, mb);
    assert!(ma.iter().filter(|m| **m != seed).count() > 40);
    let target = |run: Run, names: Option<&str>| Target {
        name: "t",
        seeds: vec![seed.clone()],
        run,
        names: names.map(str::to_string),
        head: None,
        short: 1,
    };
    watchdog();
    let panics = target(Box::new(|_| panic!("boom")), None);
    assert!(matches!(exec(&panics, &seed), Err(Failure::Panic(m)) if m.contains("boom")));
    let slow = target(
        Box::new(|_| {
            std::thread::sleep(Duration::from_millis(1100));
            Ok(())
        }),
        None,
    );
    assert!(matches!(exec(&slow, &seed), Err(Failure::Slow(_))));
    let hungry = target(
        Box::new(|_| {
            let v = vec![1u8; MAX_EXTRA_BYTES + 1];
            std::hint::black_box(&v);
            Ok(())
        }),
        None,
    );
    assert!(matches!(exec(&hungry, &seed), Err(Failure::Memory(_))));
    let unnamed = target(Box::new(|_| Err("bad".into())), Some("f.toml"));
    assert!(matches!(exec(&unnamed, &seed), Err(Failure::Unnamed(_))));
    let named = target(Box::new(|_| Err("f.toml: bad".into())), Some("f.toml"));
    assert!(matches!(exec(&named, &seed), Ok(Some(_))));
}

/// The long run (BENCHMARKS.md "Fuzzing"): `ASTRA_FUZZ_EXECS` inputs per target (default
/// 1,000,000), a corpus grown by new error shapes, failing inputs written to
/// `target/fuzz-failures/`.
#[test]
#[ignore = "long: ASTRA_FUZZ_EXECS=1000000 cargo test --release --test fuzz -- --ignored --nocapture"]
fn fuzz_long() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let execs: usize = std::env::var("ASTRA_FUZZ_EXECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let seed: u64 = std::env::var("ASTRA_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let only: Option<Vec<String>> = std::env::var("ASTRA_FUZZ_TARGETS")
        .ok()
        .map(|s| s.split(',').map(|x| x.trim().to_string()).collect());
    let dir = scratch("long");
    let out = repo("target/fuzz-failures");
    let mut failed = 0;
    println!("target              executions  accepted  failures  corpus  execs/s");
    for t in targets(&dir) {
        if only
            .as_ref()
            .is_some_and(|o| !o.iter().any(|n| n == t.name))
        {
            continue;
        }
        let s = fuzz(&t, execs, seed, true);
        println!(
            "{:<18} {:>11} {:>9} {:>9} {:>7} {:>8.0}",
            t.name,
            s.execs,
            s.accepted,
            s.failures.len(),
            s.corpus,
            s.execs as f64 / s.secs
        );
        for (i, (f, input)) in s.failures.iter().enumerate() {
            std::fs::create_dir_all(&out).expect("target/fuzz-failures");
            let p = out.join(format!("{}-{seed}-{i}.bin", t.name));
            write(&p, input);
            println!("  {}: {f}", p.display());
        }
        failed += s.failures.len();
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(failed, 0, "failing inputs in {}", out.display());
}
