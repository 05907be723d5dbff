//! `drysim-fuzz`: runs the fuzz targets for a fixed time each (docs/fuzzing.md).
//!
//! ```text
//! cargo run -p fuzz --release -- [--seconds 60] [--seed 1] [TARGET ...]
//! ```
//! Exit code 0: no finding; 1: a finding (the input is saved and its path printed); 2: usage.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[global_allocator]
static ALLOCATOR: fuzz::alloc::Counting = fuzz::alloc::Counting;

#[derive(Parser)]
#[command(name = "drysim-fuzz", about = "Fuzz drysim's parsers of outside input")]
struct Args {
    /// Seconds per target.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Seed of the mutations (the same seed runs the same inputs).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Corpus root (one directory per target).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/corpus"))]
    corpus: PathBuf,
    /// Where inputs of findings are written.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/findings"))]
    findings: PathBuf,
    /// Targets to run (default: all).
    targets: Vec<String>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let Ok(budget) = Duration::try_from_secs_f64(args.seconds) else {
        eprintln!("--seconds must be a non-negative number of seconds");
        return ExitCode::from(2);
    };
    let settings = fuzz::Settings {
        seed: args.seed,
        budget,
        findings_dir: args.findings.clone(),
        ..fuzz::Settings::default()
    };
    let mut chosen = Vec::new();
    for name in &args.targets {
        match fuzz::targets::by_name(name) {
            Some(t) => chosen.push(t),
            None => {
                let names: Vec<&str> = fuzz::TARGETS.iter().map(|t| t.name).collect();
                eprintln!("unknown target {name:?}; targets: {}", names.join(", "));
                return ExitCode::from(2);
            }
        }
    }
    if chosen.is_empty() {
        chosen = fuzz::TARGETS.iter().collect();
    }
    eprintln!("seed {}, {:.0} s per target", args.seed, args.seconds);
    for target in chosen {
        let seeds = match fuzz::engine::read_dir_inputs(&args.corpus.join(target.name)) {
            Ok(seeds) => seeds,
            Err(e) => {
                eprintln!("{}: cannot read the corpus: {e}", target.name);
                return ExitCode::FAILURE;
            }
        };
        let seeds: Vec<Vec<u8>> = seeds.into_iter().map(|(_, bytes)| bytes).collect();
        match fuzz::fuzz(target, &seeds, &settings) {
            Ok(report) => println!("{report}"),
            Err(finding) => {
                eprintln!("FINDING {finding}");
                return ExitCode::FAILURE;
            }
        }
    }
    ExitCode::SUCCESS
}
