//! Stand-alone front end of the crate's entry points until the `parta` CLI wires them:
//! `cargo run --release -p parta-collect --example parta_collect -- collect --out DIR`,
//! `... -- dataset stats DIR`, `... -- bench --trials 400`.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use parta_collect::cli::{
    BenchCollectArgs, CollectArgs, DatasetArgs, run_bench_collect, run_collect, run_dataset,
};

#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// `parta collect`.
    Collect(CollectArgs),
    /// `parta dataset`.
    Dataset(DatasetArgs),
    /// `parta bench collect`.
    Bench(BenchCollectArgs),
}

fn main() -> anyhow::Result<ExitCode> {
    match Cli::parse().command {
        Command::Collect(a) => run_collect(&a),
        Command::Dataset(a) => run_dataset(&a),
        Command::Bench(a) => run_bench_collect(&a),
    }
}
