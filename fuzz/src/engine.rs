//! A small mutation fuzzer that runs on stable Rust: inputs from the seed corpus, mutated by
//! byte-level and token-level edits, each run under `catch_unwind` with its time and its largest
//! allocation measured; an input whose outcome class ([`Outcome`]) was not seen before joins the
//! in-memory corpus, so the search spreads over the ways a parser can accept or refuse.
//!
//! Without compiler coverage this is weaker than libFuzzer at reaching deep branches; the
//! outcome classes (which error, naming which field) are its feedback instead. Everything is
//! seeded: the same seed runs the same inputs in the same order.

use crate::alloc;
use crate::targets::Target;
use geometry::random::SplitMix64;
use std::collections::HashSet;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How a target ended on one input: its class (`"ok"`, or the error kind and the field it
/// names). Distinct classes steer the engine.
pub type Outcome = String;

/// What the engine is asked to do.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Seed of every random choice.
    pub seed: u64,
    /// How long to fuzz each target.
    pub budget: Duration,
    /// Inputs are cut to this many bytes.
    pub max_len: usize,
    /// An input running longer than this is a hang: the engine saves it and aborts the process
    /// (a hang cannot be interrupted in-process).
    pub hang_after: Duration,
    /// An input making a single allocation larger than this is a finding.
    pub max_allocation: usize,
    /// Where inputs of findings are written.
    pub findings_dir: PathBuf,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            seed: 1,
            budget: Duration::from_secs(20),
            max_len: 64 * 1024,
            hang_after: Duration::from_secs(10),
            max_allocation: 64 << 20,
            findings_dir: std::env::temp_dir().join("drysim-fuzz-findings"),
        }
    }
}

/// A panic or an oversize allocation, with the input that caused it.
#[derive(Debug)]
pub struct Finding {
    /// Target name.
    pub target: &'static str,
    /// What happened.
    pub what: String,
    /// The input.
    pub input: Vec<u8>,
    /// Where the input was saved (if it could be).
    pub saved: Option<PathBuf>,
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} on a {}-byte input",
            self.target,
            self.what,
            self.input.len()
        )?;
        match &self.saved {
            Some(path) => write!(f, " (saved to {})", path.display()),
            None => write!(f, " (not saved: {:?})", preview(&self.input)),
        }
    }
}

/// What a fuzzing run did.
#[derive(Clone, Debug)]
pub struct Report {
    /// Target name.
    pub target: &'static str,
    /// Inputs run.
    pub executions: u64,
    /// Wall time spent.
    pub elapsed: Duration,
    /// Corpus size at the end (seeds plus inputs with a new outcome).
    pub corpus: usize,
    /// Distinct outcome classes seen.
    pub outcomes: usize,
    /// Inputs the target accepted (outcome `ok...`): how deep the search got.
    pub accepted: u64,
    /// Slowest single input.
    pub slowest: Duration,
    /// Largest single allocation of any input, bytes.
    pub largest_allocation: usize,
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} inputs in {:.1} s ({:.0}/s), {:.1} % accepted, corpus {}, {} outcome classes, slowest input {:.1} ms, largest allocation {} KiB",
            self.target,
            self.executions,
            self.elapsed.as_secs_f64(),
            self.executions as f64 / self.elapsed.as_secs_f64().max(1e-9),
            100.0 * self.accepted as f64 / (self.executions.max(1)) as f64,
            self.corpus,
            self.outcomes,
            self.slowest.as_secs_f64() * 1e3,
            self.largest_allocation / 1024
        )
    }
}

/// The files of a corpus directory, sorted by name (missing directory: none).
pub fn read_dir_inputs(dir: &Path) -> std::io::Result<Vec<(PathBuf, Vec<u8>)>> {
    let mut out = Vec::new();
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(e),
    };
    for entry in entries {
        let path = entry?.path();
        if path.is_file() {
            let bytes = std::fs::read(&path)?;
            out.push((path, bytes));
        }
    }
    out.sort();
    Ok(out)
}

/// The outcome of one input, or the panic message / oversize allocation it caused.
///
/// `check_allocation` is false for the warm-up: the first inputs on a thread also pay for the
/// libraries' own thread-local buffers (faer's matrix-multiply kernel reserves ~1 GB of address
/// space per thread on its first product), which no input makes bigger.
fn run_one(
    target: &Target,
    input: &[u8],
    settings: &Settings,
    check_allocation: bool,
) -> Result<Outcome, String> {
    alloc::reset_largest();
    let result = catch_unwind(AssertUnwindSafe(|| (target.run)(input)));
    let largest = alloc::largest();
    match result {
        Err(payload) => Err(format!("panic: {}", panic_message(payload.as_ref()))),
        Ok(_) if check_allocation && largest > settings.max_allocation => Err(format!(
            "allocation of {largest} bytes (limit {})",
            settings.max_allocation
        )),
        Ok(outcome) => Ok(outcome),
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(non-text panic payload)".to_string()
    }
}

/// Runs `target` on each of `inputs` (the corpus, the regression inputs): no fuzzing. A first
/// pass warms up (panics count, allocations not), the second checks allocations too.
pub fn replay(
    target: &Target,
    inputs: &[(PathBuf, Vec<u8>)],
    settings: &Settings,
) -> Result<usize, Finding> {
    let _quiet = QuietPanics::install();
    for (check, (path, input)) in inputs
        .iter()
        .map(|i| (false, i))
        .chain(inputs.iter().map(|i| (true, i)))
    {
        if let Err(what) = run_one(target, input, settings, check) {
            return Err(Finding {
                target: target.name,
                what: format!("{what} (replaying {})", path.display()),
                input: input.clone(),
                saved: Some(path.clone()),
            });
        }
    }
    Ok(inputs.len())
}

/// Fuzzes `target` for `settings.budget`, starting from `seeds`.
pub fn fuzz(target: &Target, seeds: &[Vec<u8>], settings: &Settings) -> Result<Report, Finding> {
    let _quiet = QuietPanics::install();
    let mut rng = SplitMix64::new(settings.seed ^ name_hash(target.name));
    let mut corpus: Vec<Vec<u8>> = seeds.to_vec();
    if corpus.is_empty() {
        corpus.push(Vec::new());
    }
    let mut seen = HashSet::new();
    let watchdog = Watchdog::start(target.name, settings);
    let mut report = Report {
        target: target.name,
        executions: 0,
        elapsed: Duration::ZERO,
        corpus: 0,
        outcomes: 0,
        accepted: 0,
        slowest: Duration::ZERO,
        largest_allocation: 0,
    };
    let finding = |what: String, input: Vec<u8>| {
        let saved = save(&settings.findings_dir, target.name, &input);
        Finding {
            target: target.name,
            what,
            input,
            saved,
        }
    };
    // The seeds first, unmodified: the warm-up (see `run_one`).
    for seed in seeds {
        watchdog.begin(seed);
        let outcome =
            run_one(target, seed, settings, false).map_err(|w| finding(w, seed.clone()))?;
        watchdog.end();
        seen.insert(outcome);
    }
    let started = Instant::now();
    while started.elapsed() < settings.budget {
        let parent = &corpus[rng.below(corpus.len())];
        let structured = match target.structured {
            Some(edit) if rng.below(2) == 0 => edit(parent, &mut rng),
            _ => None,
        };
        let mut input = match structured {
            Some(input) => input,
            None => {
                let mut input = parent.clone();
                for _ in 0..1 + rng.below(4) {
                    mutate(&mut input, &corpus, target.dictionary, &mut rng);
                }
                input
            }
        };
        input.truncate(settings.max_len);
        watchdog.begin(&input);
        let t0 = Instant::now();
        let result = run_one(target, &input, settings, true);
        let took = t0.elapsed();
        watchdog.end();
        report.executions += 1;
        report.slowest = report.slowest.max(took);
        report.largest_allocation = report.largest_allocation.max(alloc::largest());
        match result {
            Err(what) => return Err(finding(what, input)),
            Ok(outcome) => {
                report.accepted += u64::from(outcome.starts_with("ok"));
                // Numbers in a class (pore 17, row 3) would make every input new.
                let class: String = outcome
                    .chars()
                    .map(|c| if c.is_ascii_digit() { '#' } else { c })
                    .collect();
                if seen.insert(class) && corpus.len() < MAX_CORPUS {
                    corpus.push(input);
                }
            }
        }
    }
    report.elapsed = started.elapsed();
    report.corpus = corpus.len();
    report.outcomes = seen.len();
    Ok(report)
}

/// The in-memory corpus stops growing here (memory stays bounded on long runs).
const MAX_CORPUS: usize = 4096;

fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

/// Writes `input` to `dir/<target>-<hash>.bin`.
fn save(dir: &Path, target: &str, input: &[u8]) -> Option<PathBuf> {
    let hash = input.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    });
    let path = dir.join(format!("{target}-{hash:016x}.bin"));
    std::fs::create_dir_all(dir).ok()?;
    std::fs::write(&path, input).ok()?;
    Some(path)
}

fn preview(input: &[u8]) -> String {
    let head = &input[..input.len().min(256)];
    String::from_utf8_lossy(head).into_owned()
}

/// Integers whose bytes often break length and index arithmetic.
const INTERESTING: [u64; 14] = [
    0,
    1,
    2,
    3,
    0x7f,
    0xff,
    0x7fff,
    0xffff,
    0x7fff_ffff,
    0xffff_ffff,
    0x1_0000_0000,
    0x7fff_ffff_ffff_ffff,
    0x8000_0000_0000_0000,
    u64::MAX,
];

/// Number texts that break range checks and float parsing.
const NUMBER_TEXTS: [&str; 16] = [
    "0",
    "-0",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1.5",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "4294967296",
    "1e999",
];

/// One random edit of `input`.
fn mutate(input: &mut Vec<u8>, corpus: &[Vec<u8>], dictionary: &[&[u8]], rng: &mut SplitMix64) {
    let len = input.len();
    match rng.below(11) {
        // Flip a bit.
        0 if len > 0 => {
            let i = rng.below(len);
            input[i] ^= 1 << rng.below(8);
        }
        // A random byte.
        1 if len > 0 => {
            let i = rng.below(len);
            input[i] = rng.next_u64() as u8;
        }
        // Insert a few random bytes.
        2 => {
            let at = rng.below(len + 1);
            let n = 1 + rng.below(8);
            let bytes: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            input.splice(at..at, bytes);
        }
        // Delete a range.
        3 if len > 0 => {
            let at = rng.below(len);
            let n = 1 + rng.below((len - at).min(64));
            input.drain(at..at + n);
        }
        // Duplicate a range (grows repeated structure: rows, table entries).
        4 if len > 0 => {
            let at = rng.below(len);
            let n = 1 + rng.below((len - at).min(256));
            let piece = input[at..at + n].to_vec();
            let to = rng.below(len + 1);
            input.splice(to..to, piece);
        }
        // An interesting integer, little-endian, over 1, 2, 4 or 8 bytes.
        5 if len > 0 => {
            let width = [1usize, 2, 4, 8][rng.below(4)].min(len);
            let at = rng.below(len - width + 1);
            let value = INTERESTING[rng.below(INTERESTING.len())];
            input[at..at + width].copy_from_slice(&value.to_le_bytes()[..width]);
        }
        // A dictionary token inserted or overwriting.
        6 if !dictionary.is_empty() => {
            let token = dictionary[rng.below(dictionary.len())];
            let at = rng.below(len + 1);
            if rng.below(2) == 0 || at + token.len() > len {
                input.splice(at..at, token.iter().copied());
            } else {
                input[at..at + token.len()].copy_from_slice(token);
            }
        }
        // Replace a run of number characters by a number text that breaks ranges.
        7 if len > 0 => {
            let at = rng.below(len);
            let is_num = |b: u8| b.is_ascii_digit() || b"+-.eE".contains(&b);
            if is_num(input[at]) {
                let start = (0..=at)
                    .rev()
                    .take_while(|&i| is_num(input[i]))
                    .last()
                    .unwrap_or(at);
                let end = (at..len)
                    .take_while(|&i| is_num(input[i]))
                    .last()
                    .unwrap_or(at)
                    + 1;
                let text = NUMBER_TEXTS[rng.below(NUMBER_TEXTS.len())];
                input.splice(start..end, text.bytes());
            }
        }
        // Splice with another corpus entry.
        8 if !corpus.is_empty() => {
            let other = &corpus[rng.below(corpus.len())];
            if !other.is_empty() {
                let from = rng.below(other.len());
                let n = 1 + rng.below(other.len() - from);
                let at = rng.below(len + 1);
                let end = (at + n).min(len);
                input.splice(at..end, other[from..from + n].iter().copied());
            }
        }
        // Cut the tail (truncated files).
        9 if len > 0 => {
            input.truncate(rng.below(len));
        }
        // Swap two bytes.
        _ if len > 1 => {
            let (a, b) = (rng.below(len), rng.below(len));
            input.swap(a, b);
        }
        _ => input.push(rng.next_u64() as u8),
    }
}

/// Silences panics on the engine's threads while it runs an input (thousands of expected
/// panics would flood the terminal); panics anywhere else (a failing test's assertion) still
/// reach the hook that was installed before. The hook is wrapped once per process.
struct QuietPanics;

thread_local! {
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

impl QuietPanics {
    fn install() -> Self {
        static WRAPPED: std::sync::Once = std::sync::Once::new();
        WRAPPED.call_once(|| {
            let previous = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                if !QUIET.with(std::cell::Cell::get) {
                    previous(info);
                }
            }));
        });
        QUIET.with(|q| q.set(true));
        Self
    }
}

impl Drop for QuietPanics {
    fn drop(&mut self) {
        QUIET.with(|q| q.set(false));
    }
}

/// Aborts the process when one input runs longer than `hang_after`, after saving it.
struct Watchdog {
    /// When the running input started (`None` between inputs), and the input.
    current: Arc<Mutex<(Option<Instant>, Vec<u8>)>>,
    stop: Arc<AtomicBool>,
}

impl Watchdog {
    fn start(target: &'static str, settings: &Settings) -> Self {
        let current = Arc::new(Mutex::new((None::<Instant>, Vec::new())));
        let stop = Arc::new(AtomicBool::new(false));
        let (c, s) = (Arc::clone(&current), Arc::clone(&stop));
        let (limit, dir) = (settings.hang_after, settings.findings_dir.clone());
        std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(50));
                let guard = c.lock().unwrap_or_else(|p| p.into_inner());
                if let (Some(since), input) = &*guard {
                    if since.elapsed() > limit {
                        let saved = save(&dir, target, input);
                        eprintln!(
                            "{target}: hang: one input ran longer than {limit:?}; saved to {saved:?}"
                        );
                        std::process::abort();
                    }
                }
            }
        });
        Self { current, stop }
    }

    fn begin(&self, input: &[u8]) {
        let mut guard = self.current.lock().unwrap_or_else(|p| p.into_inner());
        guard.0 = Some(Instant::now());
        guard.1.clear();
        guard.1.extend_from_slice(input);
    }

    fn end(&self) {
        self.current.lock().unwrap_or_else(|p| p.into_inner()).0 = None;
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}
