//! `astra`: the Astra-MPC command line.

mod cli;

use clap::Parser;

fn main() {
    tune_malloc();
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        if cli::is_broken_pipe(&e) {
            return;
        }
        // One line on stderr: the whole context chain, newlines folded.
        let msg = format!("{e:#}").replace('\n', " ");
        eprintln!("error: {msg}");
        std::process::exit(1);
    }
}

/// glibc's malloc gives blocks over its mmap threshold back to the kernel when they are freed
/// and trims the top of its heap past 128 KiB free; a training step allocates and frees the
/// same tensors (megabytes each) every step, so each one came back as fresh pages the kernel
/// faulted in and zeroed: a fifth of `astra train`'s time (`perf record`, BENCHMARKS.md
/// "Training throughput"). Blocks up to 32 MiB (glibc's most) now come from the heap, which
/// keeps up to 1 GiB free and grows 256 MiB at a time, so the step reuses its memory. No
/// effect on results.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn tune_malloc() {
    // SAFETY: mallopt only sets allocator parameters; called first thing in main, before any
    // other thread exists. A value glibc refuses leaves that parameter as it was.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn tune_malloc() {}
