//! `astra`: the Astra-MPC command line.

mod cli;

use clap::Parser;

fn main() {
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
