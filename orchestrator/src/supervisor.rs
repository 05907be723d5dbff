//! Launching and watching the two peer processes.
//!
//! Each child runs in its own process group (so a Ctrl-C in the terminal reaches only the
//! orchestrator, which then stops the children in order), its standard error is copied line by
//! line into `logs/<name>.log` and kept in a short tail for error messages.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Lines of a child's standard error kept for error messages.
const TAIL_LINES: usize = 20;

/// How a child ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ending {
    /// Exited with this code.
    Exited(i32),
    /// Killed by this signal.
    Signalled(i32),
    /// Neither (a stopped child; not reported by `wait`): the raw wait status.
    Other(i32),
}

impl Ending {
    fn from_status(status: ExitStatus) -> Self {
        match (status.code(), status.signal()) {
            (Some(code), _) => Self::Exited(code),
            (None, Some(signal)) => Self::Signalled(signal),
            (None, None) => Self::Other(status.into_raw()),
        }
    }
}

impl std::fmt::Display for Ending {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Exited(code) => write!(f, "exited with code {code}"),
            Self::Signalled(signal) => write!(
                f,
                "was killed by signal {signal} ({})",
                signal_name(*signal)
            ),
            Self::Other(status) => write!(f, "ended with wait status {status:#x}"),
        }
    }
}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGBUS => "SIGBUS",
        libc::SIGABRT => "SIGABRT",
        _ => "other",
    }
}

/// One supervised child process.
pub struct Peer {
    /// Name used in messages (`pnm-proc`, `dem-proc`).
    pub name: &'static str,
    child: Child,
    ending: Option<Ending>,
    tail: Arc<Mutex<VecDeque<String>>>,
    log_thread: Option<JoinHandle<()>>,
    /// The command line, for run.json.
    pub command_line: Vec<String>,
}

impl Peer {
    /// Starts `program args...` with stderr captured into `log_path`.
    pub fn spawn(
        name: &'static str,
        program: &Path,
        args: &[String],
        log_path: &Path,
    ) -> std::io::Result<Self> {
        // Appended to: a resumed run (docs/restart.md) keeps the log of the part before.
        let mut log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log_path)?;
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .process_group(0)
            .spawn()?;
        let tail = Arc::new(Mutex::new(VecDeque::with_capacity(TAIL_LINES)));
        let log_thread = child.stderr.take().map(|stderr| {
            let tail = Arc::clone(&tail);
            std::thread::spawn(move || {
                for line in BufReader::new(stderr).lines() {
                    let Ok(line) = line else { break };
                    // The log is best effort: a full disk must not stop the supervision.
                    let _ = writeln!(log, "{line}");
                    let _ = log.flush();
                    if let Ok(mut tail) = tail.lock() {
                        if tail.len() == TAIL_LINES {
                            tail.pop_front();
                        }
                        tail.push_back(line);
                    }
                }
            })
        });
        let mut command_line = vec![program.display().to_string()];
        command_line.extend(args.iter().cloned());
        Ok(Self {
            name,
            child,
            ending: None,
            tail,
            log_thread,
            command_line,
        })
    }

    /// Operating-system process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// How the child ended, if it has; never blocks.
    pub fn poll(&mut self) -> Option<Ending> {
        if self.ending.is_none() {
            if let Ok(Some(status)) = self.child.try_wait() {
                self.ending = Some(Ending::from_status(status));
            }
        }
        self.ending.clone()
    }

    /// Waits up to `timeout` for the child to exit, then kills it. Returns how it ended.
    pub fn finish(&mut self, timeout: Duration) -> Ending {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(ending) = self.poll() {
                return ending;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.kill()
    }

    /// Kills the child (SIGKILL) and reaps it.
    pub fn kill(&mut self) -> Ending {
        if let Some(ending) = self.poll() {
            return ending;
        }
        let _ = self.child.kill();
        match self.child.wait() {
            Ok(status) => {
                let ending = Ending::from_status(status);
                self.ending = Some(ending.clone());
                ending
            }
            Err(_) => Ending::Signalled(libc::SIGKILL),
        }
    }

    /// The last lines the child wrote to standard error, after its log reader has drained
    /// (call after the child ended).
    pub fn stderr_tail(&mut self) -> Vec<String> {
        if self.ending.is_some() {
            if let Some(handle) = self.log_thread.take() {
                let _ = handle.join();
            }
        }
        self.tail
            .lock()
            .map(|t| t.iter().cloned().collect())
            .unwrap_or_default()
    }

    /// The most telling line of the tail: the last one that mentions an error, else the last.
    pub fn last_error_line(&mut self) -> Option<String> {
        let tail = self.stderr_tail();
        tail.iter()
            .rev()
            .find(|l| l.contains("ERROR") || l.to_lowercase().contains("error"))
            .or(tail.last())
            .cloned()
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        // Never leave a child behind, whatever path ended the run.
        self.kill();
    }
}

/// The default program for a role: the binary of that name beside the orchestrator's own.
pub fn default_program(name: &str) -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|dir| dir.join(name)))
        .unwrap_or_else(|| PathBuf::from(name))
}
