//! Exchange benchmark: round trip of forces and positions between two processes through the
//! protocol's shared-memory channels, against the same writes and reads inside one process.
//!
//! `cargo run --release -p benchmarks --bin exchange` prints, per particle count, the in-process
//! time, the cross-process round trip and their ratio. One round trip = write 3N forces, read
//! them, write 3N positions, read them (the second and third in the other process).

use protocol::messages::{ForceHeader, PositionHeader};
use protocol::services::{Channel, Process, RunId};
use protocol::transport::Transport;
use std::hint::black_box;
use std::time::{Duration, Instant};

const TIMEOUT: Duration = Duration::from_secs(30);

/// Value `i` of the payload of `step` (both sides write the same numbers).
fn value(step: u64) -> impl Fn(usize) -> f64 {
    let offset = step as f64;
    move |i| i as f64 + offset
}

fn fill(values: &mut [f64], step: u64) {
    let value = value(step);
    for (i, v) in values.iter_mut().enumerate() {
        *v = value(i);
    }
}

/// Reads every value (four independent sums, so the loop is bound by memory, not by the
/// latency of one chain of additions).
fn read(values: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let chunks = values.chunks_exact(4);
    let rest: f64 = chunks.remainder().iter().sum();
    for c in chunks {
        for k in 0..4 {
            acc[k] += c[k];
        }
    }
    acc.iter().sum::<f64>() + rest
}

/// Best of three measurements, to keep other load on the machine out of the numbers.
fn best_of_three(
    mut measure: impl FnMut() -> Result<Duration, protocol::ProtocolError>,
) -> Result<Duration, protocol::ProtocolError> {
    let mut best = Duration::MAX;
    for _ in 0..3 {
        best = best.min(measure()?);
    }
    Ok(best)
}

fn rounds_for(n: usize) -> u64 {
    // About 2e8 values moved per measurement, at least 20 rounds.
    (2e8 / (n as f64 * 6.0)).clamp(20.0, 20_000.0) as u64
}

/// Same work in one process: two buffers written and read in turn.
fn in_process(n: usize, rounds: u64) -> Duration {
    let mut forces = vec![0.0; 3 * n];
    let mut positions = vec![0.0; 3 * n];
    let start = Instant::now();
    for step in 0..rounds {
        fill(&mut forces, step);
        black_box(read(black_box(&forces)));
        fill(&mut positions, step);
        black_box(read(black_box(&positions)));
    }
    start.elapsed() / rounds as u32
}

fn run_id(n: usize) -> RunId {
    use std::sync::atomic::{AtomicU32, Ordering};
    static RUN: AtomicU32 = AtomicU32::new(0);
    let k = RUN.fetch_add(1, Ordering::Relaxed);
    RunId::new(&format!("bench-{}-{n}-{k}", std::process::id())).expect("valid run id")
}

/// The "PNM" side: sends forces, waits for positions, in this process.
fn cross_process(n: usize, rounds: u64) -> Result<Duration, protocol::ProtocolError> {
    let run = run_id(n);
    let transport = Transport::new(&run, Process::Pnm, false)?;
    let forces =
        transport.slice_sender::<f64, ForceHeader>(Channel::Forces, 3 * n, &[Process::Dem])?;
    let positions = transport.slice_receiver::<f64, PositionHeader>(Channel::Positions)?;
    let exe = std::env::current_exe()
        .map_err(|e| protocol::ProtocolError::transport("current exe", e))?;
    let mut child = std::process::Command::new(exe)
        .args(["--peer", run.as_str(), &n.to_string(), &rounds.to_string()])
        .spawn()
        .map_err(|e| protocol::ProtocolError::transport("spawn peer", e))?;
    let what = || "the peer".to_string();
    // The peer announces itself with one positions sample once its ports exist.
    let hello = transport.wait_for(&what, TIMEOUT, || positions.try_receive(), || Ok(()))?;
    drop(hello);
    let warmup = 3;
    let mut start = Instant::now();
    for step in 0..rounds + warmup {
        if step == warmup {
            start = Instant::now();
        }
        let header = ForceHeader {
            coupling_step: step,
            ..ForceHeader::default()
        };
        forces.send_from_fn(3 * n, header, value(step))?;
        let sample = transport.wait_for(&what, TIMEOUT, || positions.try_receive(), || Ok(()))?;
        black_box(read(sample.payload()));
    }
    let elapsed = start.elapsed() / rounds as u32;
    let _ = child.wait();
    drop((forces, positions, transport));
    protocol::resources::remove_leftovers(&run);
    Ok(elapsed)
}

/// The "DEM" side, in the child process.
fn peer(run: &str, n: usize, rounds: u64) -> Result<(), protocol::ProtocolError> {
    let run = RunId::new(run)?;
    let transport = Transport::new(&run, Process::Dem, false)?;
    let forces = transport.slice_receiver::<f64, ForceHeader>(Channel::Forces)?;
    let positions = transport.slice_sender::<f64, PositionHeader>(
        Channel::Positions,
        3 * n,
        &[Process::Pnm],
    )?;
    let header = |coupling_step| PositionHeader {
        coupling_step,
        ..PositionHeader::default()
    };
    positions.send_from_fn(3 * n, header(0), value(0))?;
    let what = || "forces".to_string();
    for _ in 0..rounds + 3 {
        let sample = transport.wait_for(&what, TIMEOUT, || forces.try_receive(), || Ok(()))?;
        let step = sample.user_header().coupling_step;
        black_box(read(sample.payload()));
        drop(sample);
        positions.send_from_fn(3 * n, header(step), value(step))?;
    }
    // Keep the publisher alive until the last sample was read.
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() == 5 && args[1] == "--peer" {
        peer(&args[2], args[3].parse()?, args[4].parse()?)?;
        return Ok(());
    }
    println!(
        "| particles | payload (MB) | in-process (us) | cross-process round trip (us) | ratio |"
    );
    println!("|---:|---:|---:|---:|---:|");
    for n in [1usize, 100, 1_000, 10_000, 100_000, 1_000_000] {
        let rounds = rounds_for(n);
        let local = best_of_three(|| Ok(in_process(n, rounds)))?;
        let remote = best_of_three(|| cross_process(n, rounds))?;
        println!(
            "| {n} | {:.3} | {:.2} | {:.2} | {:.2} |",
            (n * 24) as f64 / 1e6,
            local.as_secs_f64() * 1e6,
            remote.as_secs_f64() * 1e6,
            remote.as_secs_f64() / local.as_secs_f64().max(1e-12)
        );
    }
    Ok(())
}
