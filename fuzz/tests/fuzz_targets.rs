//! Every fuzz target: the committed corpus and regression inputs replay without a finding, and
//! a fixed-time fuzzing run (`DRYSIM_FUZZ_SECONDS`, default 20 s per target; 0 skips it) finds
//! nothing. A finding fails the test with the input's saved path (docs/fuzzing.md).

use fuzz::engine::read_dir_inputs;
use fuzz::{Settings, Target};
use std::path::Path;
use std::time::Duration;

#[global_allocator]
static ALLOCATOR: fuzz::alloc::Counting = fuzz::alloc::Counting;

/// Seconds per target when `DRYSIM_FUZZ_SECONDS` is not set.
const DEFAULT_SECONDS: f64 = 20.0;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn target(name: &str) -> &'static Target {
    fuzz::targets::by_name(name).expect("target exists")
}

fn inputs(dir: &str, name: &str) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    read_dir_inputs(&root().join(dir).join(name)).expect("readable corpus")
}

fn settings() -> Settings {
    let seconds = std::env::var("DRYSIM_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(DEFAULT_SECONDS);
    Settings {
        budget: Duration::from_secs_f64(seconds.max(0.0)),
        findings_dir: std::env::temp_dir().join("drysim-fuzz-findings"),
        ..Settings::default()
    }
}

fn check(name: &str) {
    let target = target(name);
    let corpus = inputs("corpus", name);
    assert!(!corpus.is_empty(), "{name}: no seed corpus");
    let settings = settings();
    let mut all = corpus.clone();
    all.extend(inputs("regressions", name));
    if let Err(finding) = fuzz::replay(target, &all, &settings) {
        panic!("{finding}");
    }
    if settings.budget.is_zero() {
        return;
    }
    let seeds: Vec<Vec<u8>> = corpus.into_iter().map(|(_, bytes)| bytes).collect();
    match fuzz::fuzz(target, &seeds, &settings) {
        Ok(report) => {
            println!("{report}");
            assert!(report.executions > 0, "{report}");
        }
        Err(finding) => panic!("seed {}: {finding}", settings.seed),
    }
}

#[test]
fn config_toml() {
    check("config_toml");
}

#[test]
fn packing_csv() {
    check("packing_csv");
}

#[test]
fn network_file() {
    check("network_file");
}

#[test]
fn protocol_messages() {
    check("protocol_messages");
}

#[test]
fn checkpoint_file() {
    check("checkpoint_file");
}

#[test]
fn vtk_frame() {
    check("vtk_frame");
}

/// The regression inputs are refused for the reason their fix gives, not merely without a
/// panic.
#[test]
fn regressions_are_refused_by_name() {
    let net = inputs("regressions", "network_file");
    let (_, bytes) = net
        .iter()
        .find(|(p, _)| p.ends_with("main-sphere-count-beyond-spheres.bin"))
        .expect("regression input");
    assert_eq!(
        (target("network_file").run)(bytes),
        "format:inconsistent network"
    );
    let msgs = inputs("regressions", "protocol_messages");
    let (_, bytes) = msgs
        .iter()
        .find(|(p, _)| p.ends_with("particle-count-times-three-overflows.bin"))
        .expect("regression input");
    let outcome = (target("protocol_messages").run)(bytes);
    assert!(outcome.contains("PayloadLength"), "{outcome}");
}

/// Every target has a seed corpus and the corpus stays small (it is committed).
#[test]
fn corpus_is_there_and_small() {
    for t in &fuzz::TARGETS {
        let seeds = inputs("corpus", t.name);
        assert!(!seeds.is_empty(), "{}", t.name);
        let bytes: usize = seeds.iter().map(|(_, b)| b.len()).sum();
        assert!(bytes <= 64 * 1024, "{}: {bytes} bytes of seeds", t.name);
    }
}
