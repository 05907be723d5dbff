//! Test doubles for the peer processes and helpers for the integration tests.
//!
//! `test-pnm` and `test-dem` speak the real protocol through [`protocol::peer`] but carry no
//! physics: they send deterministic payloads ([`payload_value`]) and check, value by value,
//! that what they receive is exactly what the other side wrote for that step and particle.
//! Flags make them fail on purpose (die, hang, send NaN or a short payload, lie in the
//! handshake) so the orchestrator's supervision can be tested.

use geometry::random::SplitMix64;
use protocol::messages::{Command, Control, Hello, Role};
use protocol::packing::{Packing, Sphere};
use protocol::peer::PeerSetup;
use protocol::services::{Channel, Process};
use protocol::transport::Transport;
use protocol::{InputError, ProtocolError};
use std::path::{Path, PathBuf};

/// Which payload a value belongs to.
#[derive(Clone, Copy, Debug)]
pub enum Payload {
    /// PNM -> DEM forces.
    Forces = 1,
    /// DEM -> PNM positions.
    Positions = 2,
}

/// The value the sender writes (and the receiver expects) at `index` of the `payload` of
/// coupling step `step`: the first draw of a SplitMix64 seeded with (payload, step, index),
/// uniform in [-1, 1), so any lost, repeated, reordered or misplaced value is caught.
pub fn payload_value(payload: Payload, step: u64, index: usize) -> f64 {
    let seed = ((payload as u64) << 58) ^ (step << 32) ^ index as u64;
    SplitMix64::new(seed).uniform(-1.0, 1.0)
}

/// The whole `payload` of coupling step `step` for `particles` particles, written into `buffer`
/// (reused from step to step).
pub fn fill_payload(buffer: &mut Vec<f64>, payload: Payload, step: u64, particles: u64) {
    buffer.clear();
    buffer.extend((0..particles as usize * 3).map(|i| payload_value(payload, step, i)));
}

/// Index of the first value that differs from the expected payload, if any.
pub fn first_mismatch(payload: Payload, step: u64, values: &[f64]) -> Option<usize> {
    values
        .iter()
        .enumerate()
        .position(|(i, v)| v.to_bits() != payload_value(payload, step, i).to_bits())
}

/// A simple cubic packing of `n` equal spheres (radius 0.5 mm, spacing 1 mm).
pub fn lattice_packing(n: usize) -> Packing {
    let side = (n as f64).cbrt().ceil() as usize;
    let spheres = (0..n)
        .map(|i| Sphere {
            centre: [
                (i % side) as f64 * 1e-3,
                ((i / side) % side) as f64 * 1e-3,
                (i / (side * side)) as f64 * 1e-3,
            ],
            radius: 0.5e-3,
        })
        .collect();
    // n >= 1 and all radii positive: cannot fail.
    Packing::new(spheres).expect("valid lattice")
}

/// The packages whose binaries the tests run: the three processes, the test peers and the
/// example DEM peer (`configs/mono100-rust-dem.toml`). Not the benchmark binaries, which no
/// test runs (built here, they were compiled inside the first integration test).
const BINARY_PACKAGES: [&str; 5] = [
    "orchestrator",
    "pnm-proc",
    "dem-proc",
    "integration-tests",
    "rust-dem",
];

/// Path of a binary of the `BINARY_PACKAGES`, built on first use.
///
/// `cargo test` does not build other packages' binaries (and would not rebuild a stale one),
/// so the first call runs `cargo build --bins` for those packages in the profile of the
/// running tests; later calls only return the path.
pub fn workspace_binary(name: &str) -> PathBuf {
    static BUILT: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    // Test executables live in target/<profile>/deps; binaries in target/<profile>.
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target directory")
        .to_path_buf();
    let built = BUILT.get_or_init(|| {
        let cargo = option_env!("CARGO").unwrap_or("cargo");
        let mut cmd = std::process::Command::new(cargo);
        cmd.args(["build", "--bins", "--quiet"])
            .args(BINARY_PACKAGES.iter().flat_map(|p| ["-p", p]))
            .current_dir(env!("CARGO_MANIFEST_DIR"));
        if dir.file_name().is_some_and(|p| p == "release") {
            cmd.arg("--release");
        }
        match cmd.status() {
            Ok(status) if status.success() => Ok(()),
            Ok(status) => Err(format!(
                "cargo build --bins {BINARY_PACKAGES:?} failed: {status}"
            )),
            Err(e) => Err(format!("cannot run cargo: {e}")),
        }
    });
    if let Err(e) = built {
        panic!("{e}");
    }
    let path = dir.join(name);
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// A scratch directory with a packing and a config pointing at the test peers.
pub struct Fixture {
    /// The directory (removed on drop).
    pub dir: tempfile::TempDir,
    /// Number of particles in its packing.
    pub particles: usize,
}

/// What to put in the fixture's config.
#[derive(Clone, Debug)]
pub struct Setup {
    /// `"one-way"` or `"two-way"`.
    pub mode: &'static str,
    /// Coupling steps.
    pub max_steps: u64,
    /// Per-step timeout in seconds.
    pub step_timeout_s: f64,
    /// Extra flags for test-pnm (before `serve`).
    pub pnm_args: Vec<String>,
    /// Extra flags for test-dem (before `serve`).
    pub dem_args: Vec<String>,
}

impl Default for Setup {
    fn default() -> Self {
        Self {
            mode: "two-way",
            max_steps: 10,
            step_timeout_s: 30.0,
            pnm_args: Vec::new(),
            dem_args: Vec::new(),
        }
    }
}

impl Fixture {
    /// Writes a lattice packing of `particles` spheres.
    pub fn new(particles: usize) -> Self {
        let dir = tempfile::tempdir().expect("temporary directory");
        lattice_packing(particles)
            .write(&dir.path().join("packing.csv"))
            .expect("write packing");
        Self { dir, particles }
    }

    /// Writes `run.toml` for `setup` and returns its path.
    pub fn config(&self, setup: &Setup) -> PathBuf {
        let quote = |args: &[String]| {
            args.iter()
                .map(|a| format!("{a:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let text = format!(
            "[run]\nname = \"test\"\npacking = \"packing.csv\"\n\n[coupling]\nmode = \"{}\"\nmax_steps = {}\nstep_timeout_s = {}\nstartup_timeout_s = 60.0\n\n[processes.pnm]\nprogram = {:?}\nargs = [{}]\n\n[processes.dem]\nprogram = {:?}\nargs = [{}]\n",
            setup.mode,
            setup.max_steps,
            setup.step_timeout_s,
            workspace_binary("test-pnm").display().to_string(),
            quote(&setup.pnm_args),
            workspace_binary("test-dem").display().to_string(),
            quote(&setup.dem_args),
        );
        let path = self.dir.path().join("run.toml");
        std::fs::write(&path, text).expect("write config");
        path
    }

    /// The results directory the tests pass to [`run_orchestrator`].
    pub fn out(&self) -> PathBuf {
        self.dir.path().join("out")
    }
}

/// How an orchestrator run ended.
#[derive(Debug)]
pub struct Finished {
    /// Exit code (None if killed by a signal).
    pub code: Option<i32>,
    /// Its standard error.
    pub stderr: String,
    /// When it exited.
    pub ended_at: std::time::SystemTime,
}

/// A unique run id for a test (tests run in parallel).
pub fn unique_run_id(tag: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed),
        tag
    )
}

/// The command `orchestrator run CONFIG --out OUT --run-id ID`, not started (the caller
/// chooses its output and how to wait for it).
pub fn orchestrator_run(config: &Path, out: &Path, run_id: &str) -> std::process::Command {
    let mut cmd = std::process::Command::new(workspace_binary("orchestrator"));
    cmd.arg("run")
        .arg(config)
        .arg("--out")
        .arg(out)
        .arg("--run-id")
        .arg(run_id);
    cmd
}

/// The newest checkpoint directory of a results directory.
pub fn newest_checkpoint(out: &Path) -> PathBuf {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(out.join("checkpoints"))
        .expect("checkpoints/")
        .flatten()
        .map(|e| e.path())
        .collect();
    dirs.sort();
    dirs.pop().expect("a checkpoint")
}

/// Runs `orchestrator run CONFIG --out OUT --run-id ID` to completion.
pub fn run_orchestrator(config: &Path, out: &Path, run_id: &str) -> Finished {
    let output = orchestrator_run(config, out, run_id)
        .env("DRYSIM_LOG", "info")
        .output()
        .expect("start orchestrator");
    Finished {
        code: output.status.code(),
        stderr: String::from_utf8_lossy(&output.stderr).into_owned(),
        ended_at: std::time::SystemTime::now(),
    }
}

/// Data rows of `steps.csv` (header checked), as their coupling step numbers.
pub fn completed_steps(out: &Path) -> Vec<u64> {
    let text = std::fs::read_to_string(out.join("steps.csv")).expect("steps.csv");
    let mut lines = text.lines();
    assert!(
        lines
            .next()
            .is_some_and(|h| h.starts_with("coupling_step,")),
        "steps.csv header"
    );
    lines
        .map(|l| {
            let fields: Vec<&str> = l.split(',').collect();
            assert_eq!(fields.len(), 16, "complete steps.csv row: {l}");
            fields[0].parse().expect("step number")
        })
        .collect()
}

/// The text of a peer's log in the results directory.
pub fn peer_log(out: &Path, name: &str) -> String {
    std::fs::read_to_string(out.join("logs").join(format!("{name}.log"))).unwrap_or_default()
}

/// Written by a test peer just before it SIGKILLs itself: the Unix time in nanoseconds.
pub fn record_kill_time(work_dir: &Path) {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let _ = std::fs::write(work_dir.join("killed_at"), now.to_string());
}

/// When a test peer killed itself, read back from its work directory.
pub fn kill_time(work_dir: &Path) -> Option<std::time::SystemTime> {
    let text = std::fs::read_to_string(work_dir.join("killed_at")).ok()?;
    let nanos: u64 = text.trim().parse().ok()?;
    Some(std::time::UNIX_EPOCH + std::time::Duration::from_nanos(nanos))
}

/// Fault flags both test peers understand (put before `serve` on their command line).
#[derive(clap::Args, Clone, Debug)]
pub struct FaultFlags {
    /// SIGKILL itself when this step arrives.
    #[arg(long)]
    pub die_at_step: Option<u64>,
    /// Stop answering at this step.
    #[arg(long)]
    pub hang_at_step: Option<u64>,
    /// Say hello with this protocol version (and nothing else: the run must be refused).
    #[arg(long)]
    pub protocol_version: Option<u32>,
    /// Announce this many particles more than the packing has.
    #[arg(long, default_value_t = 0)]
    pub particle_offset: i64,
    /// Pause `pause_s` when one of these steps arrives (then answer as usual): holds a fast
    /// run still while a test samples it.
    #[arg(long, value_delimiter = ',')]
    pub pause_at_steps: Vec<u64>,
    /// Seconds of each pause of `pause_at_steps`.
    #[arg(long, default_value_t = 0.0)]
    pub pause_s: f64,
}

/// The `serve` subcommand of a test peer.
#[derive(clap::Subcommand, Clone, Debug)]
pub enum Serve {
    /// Serve one coupled run.
    Serve(protocol::cli::ServeArgs),
}

/// Why a test peer stopped.
#[derive(Debug, thiserror::Error)]
pub enum DoubleError {
    /// Its config or packing was refused.
    #[error(transparent)]
    Input(#[from] InputError),
    /// The exchange failed (a payload that differs from what the other side wrote included:
    /// [`ProtocolError::Refused`]).
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// A state file could not be written, or the one to resume from was refused.
    #[error("checkpoint")]
    Checkpoint(#[from] protocol::checkpoint::CheckpointError),
}

impl DoubleError {
    /// The exit code: that of the input or protocol error; 4 for a refused state file (as
    /// drysim's peers).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Input(e) => e.exit_code(),
            Self::Protocol(e) => e.exit_code(),
            Self::Checkpoint(_) => protocol::exit_code::INPUT,
        }
    }
}

/// What a test peer does after loading its inputs.
pub enum Start {
    /// Connect with these settings and serve the run.
    Connect(PeerSetup),
    /// The hello with a wrong protocol version was sent and refused: nothing more to do.
    Refused,
}

impl FaultFlags {
    /// Loads the inputs (the protocol's sections only, as a DEM of your own would) and the
    /// connection settings with the announced values the flags falsify. With
    /// `--protocol-version` the hello is sent here ([`hello_with_version`]) and the run ends.
    pub fn start(
        &self,
        args: &protocol::cli::ServeArgs,
        role: Role,
        bond_count: impl FnOnce(u64) -> u64,
    ) -> Result<Start, DoubleError> {
        let inputs = args.load_peer_inputs()?;
        let n = inputs.packing.len() as u64;
        let mut setup = args.peer_setup(&inputs.config.coupling, &inputs.packing, bond_count(n))?;
        setup.particle_count = n.saturating_add_signed(self.particle_offset);
        match self.protocol_version {
            None => Ok(Start::Connect(setup)),
            Some(version) => match hello_with_version(&setup, role, version) {
                Err(ProtocolError::StoppedDuringHandshake) => Ok(Start::Refused),
                Err(e) => Err(e.into()),
                Ok(()) => Err(ProtocolError::UnexpectedCommand {
                    expected: "Stop",
                    found: Command::Start as u32,
                }
                .into()),
            },
        }
    }

    /// Dies (SIGKILL, after recording the time) or hangs if the flags say so for `step`.
    pub fn act_at(&self, step: u64, work_dir: &Path) {
        if self.die_at_step == Some(step) {
            record_kill_time(work_dir);
            let me = rustix::process::getpid();
            let _ = rustix::process::kill_process(me, rustix::process::Signal::KILL);
        }
        if self.pause_at_steps.contains(&step) {
            std::thread::sleep(std::time::Duration::from_secs_f64(self.pause_s));
        }
        if self.hang_at_step == Some(step) {
            loop {
                std::thread::sleep(std::time::Duration::from_secs(3600));
            }
        }
    }
}

/// Says hello as `role` with protocol `version`, as a peer built against another protocol
/// version would, and waits for the orchestrator's answer: `Ok` if it starts the run anyway,
/// [`ProtocolError::StoppedDuringHandshake`] if it refuses (as it must for a wrong version).
/// Uses the raw transport: [`protocol::peer`] always announces its own version.
pub fn hello_with_version(
    setup: &PeerSetup,
    role: Role,
    version: u32,
) -> Result<(), ProtocolError> {
    let transport = Transport::new(&setup.run, Process::from(role), true)?;
    let control = transport.message_receiver::<Control>(Channel::Control)?;
    let hello = transport.message_sender::<Hello>(Channel::Hello, &[Process::Orchestrator])?;
    hello.send(Hello {
        protocol_version: version,
        ..setup.hello(role)
    })?;
    let answer = transport.wait_for(
        &|| "the orchestrator's answer to the hello".to_string(),
        setup.startup_timeout,
        || control.try_receive(),
        || Ok(()),
    )?;
    match answer.command() {
        Some(Command::Stop) => Err(ProtocolError::StoppedDuringHandshake),
        _ => Ok(()),
    }
}

/// Logs the error and maps it to the peer's exit code.
pub fn exit_with(result: Result<(), DoubleError>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            std::process::ExitCode::from(e.exit_code())
        }
    }
}

/// `configs/mono37.toml` with `overrides` (`section.key = value` TOML lines merged in), written
/// into `dir` with the boundary-layer packing path made absolute.
pub fn mono37_config(dir: &Path, name: &str, overrides: &str) -> PathBuf {
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut table: toml::Table =
        toml::from_str(&std::fs::read_to_string(configs.join("mono37.toml")).expect("mono37"))
            .expect("toml");
    let extra: toml::Table = toml::from_str(overrides).expect("override toml");
    let bl = configs.join("packings/mono100.csv");
    let mut sections = extra;
    sections
        .entry("network")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .expect("[network]")
        .insert(
            "boundary_layer_packing".into(),
            toml::Value::String(bl.canonicalize().expect("bl packing").display().to_string()),
        );
    // Bound the relaxation so the debug-build suite stays short: Mono 37 (coordination ~3) has
    // a few steps that relax like a mechanism and would use the default 200 000 iterations
    // (docs/dem.md).
    sections
        .entry("dem")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .expect("[dem]")
        .entry("max_iterations")
        .or_insert(toml::Value::Integer(20_000));
    for (section, values) in sections {
        let target = table
            .entry(section)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .expect("section");
        for (k, v) in values.as_table().expect("section table") {
            target.insert(k.clone(), v.clone());
        }
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&table).expect("toml")).expect("write config");
    path
}

/// The text of a file, or a panic naming it.
pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every file of the results directory that must be the same in two runs of one config.
pub fn results_files(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut names = vec![
        "steps.csv".to_string(),
        "forces.csv".into(),
        "bonds.csv".into(),
        "drying.csv".into(),
        "profiles.csv".into(),
        "damage.json".into(),
        "packing/packing.csv".into(),
    ];
    let mut frames: Vec<String> = std::fs::read_dir(out.join("vtk"))
        .expect("vtk/")
        .flatten()
        .map(|e| format!("vtk/{}", e.file_name().to_string_lossy()))
        .collect();
    frames.sort();
    names.extend(frames);
    names
        .into_iter()
        .map(|n| {
            let bytes = std::fs::read(out.join(&n)).unwrap_or_else(|e| panic!("{n}: {e}"));
            (n, bytes)
        })
        .collect()
}
