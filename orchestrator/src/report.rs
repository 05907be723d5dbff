//! The short end-of-run summary: what a researcher looks at first (drying time, forces, damage)
//! and where the time went (stages and peers, with their shares, as LAMMPS's end-of-run
//! breakdown). Built from the files of a results directory, so it reports exactly what was
//! written, also for a run that stopped early, and `orchestrator summary DIR` can print it again.

use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A results file the summary could not read.
#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    /// The file could not be opened or read.
    #[error("cannot read {path}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A JSON file is not valid JSON.
    #[error("{path} is not valid JSON")]
    Json {
        /// The file.
        path: PathBuf,
        /// Where and why.
        #[source]
        source: serde_json::Error,
    },
    /// `drying.csv` has a row or header the summary cannot read.
    #[error("{path}: unreadable row")]
    Csv {
        /// The file.
        path: PathBuf,
        /// Where and why.
        #[source]
        source: csv::Error,
    },
}

/// The summary of the run in `dir` (needs `run.json`; `damage.json` and `drying.csv` are
/// summarised when present).
pub fn summarise(dir: &Path) -> Result<String, SummaryError> {
    let run = read_json(&dir.join("run.json"))?;
    let damage = optional(read_json(&dir.join("damage.json")))?;
    let drying = optional(last_drying_row(&dir.join("drying.csv")))?.flatten();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Run summary: {} ({}, {} coupling steps, exit code {})",
        dir.display(),
        text(&run["status"]),
        number(&run["steps_completed"]),
        number(&run["exit_code"]),
    );
    if let Some(row) = drying {
        let _ = writeln!(
            s,
            "  drying    {:.3} h to saturation {:.3} ({} drying steps)",
            row.time_s / SECONDS_PER_HOUR,
            row.saturation,
            row.step
        );
    }
    if let Some(d) = &damage {
        let _ = writeln!(
            s,
            "  forces    largest capillary force {:.3e} N; largest bond utilisation {:.3} at S = {:.3}",
            float(&d["max_capillary_force_n"]),
            float(&d["max_bond_utilisation"]),
            float(&d["max_bond_utilisation_saturation"]),
        );
        let _ = writeln!(
            s,
            "  damage    {} of {} bonds broken ({:.1} %: tension {}, shear {}, mode unknown {}), strengths {}",
            number(&d["bonds_broken"]),
            number(&d["bonds_initiated"]),
            float(&d["damage_percent"]),
            number(&d["broken_tension"]),
            number(&d["broken_shear"]),
            number(&d["broken_mode_unknown"]),
            text(&d["strengths"]),
        );
    }
    let timings = &run["timings"];
    let total = float(&timings["total"]);
    let _ = writeln!(
        s,
        "  time      {total:.2} s wall: {}",
        shares(timings, total, &["total"])
    );
    if let Some(peers) = run["peer_timings"].as_object() {
        for (peer, stages) in peers {
            let _ = writeln!(s, "  {peer:<9} {}", shares(stages, total, &[]));
        }
    }
    Ok(s)
}

/// Seconds per hour, for the drying time.
const SECONDS_PER_HOUR: f64 = 3600.0;

/// The stages of a `{"stage": seconds}` map, largest first, with their share of `total`.
/// A stage without a number (`null`: not measured, e.g. the exchange of a run whose peer
/// stopped before writing its timings) is named as such at the end.
fn shares(stages: &Value, total: f64, skip: &[&str]) -> String {
    let Some(map) = stages.as_object() else {
        return String::from("(none)");
    };
    let named = map
        .iter()
        .filter(|(name, _)| !skip.contains(&name.as_str()));
    let unmeasured: Vec<&String> = named
        .clone()
        .filter(|(_, seconds)| seconds.as_f64().is_none())
        .map(|(name, _)| name)
        .collect();
    let mut stages: Vec<(&String, f64)> = named
        .filter_map(|(name, seconds)| Some((name, seconds.as_f64()?)))
        .collect();
    stages.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(b.0)));
    let parts: Vec<String> = stages
        .into_iter()
        .map(|(name, t)| {
            if total > 0.0 {
                format!("{name} {t:.2} s ({:.1} %)", 100.0 * t / total)
            } else {
                format!("{name} {t:.2} s")
            }
        })
        .collect();
    let mut text = parts.join(", ");
    for name in unmeasured {
        text.push_str(&format!(", {name} not measured"));
    }
    text
}

/// The last row of `drying.csv`: the end of the drying as far as it went.
#[derive(Debug, serde::Deserialize)]
struct DryingRow {
    step: u64,
    time_s: f64,
    saturation: f64,
}

fn last_drying_row(path: &Path) -> Result<Option<DryingRow>, SummaryError> {
    let file = std::fs::File::open(path).map_err(|source| SummaryError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut last = None;
    for row in csv::Reader::from_reader(std::io::BufReader::new(file)).deserialize() {
        last = Some(row.map_err(|source| SummaryError::Csv {
            path: path.to_path_buf(),
            source,
        })?);
    }
    Ok(last)
}

fn read_json(path: &Path) -> Result<Value, SummaryError> {
    let text = std::fs::read_to_string(path).map_err(|source| SummaryError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| SummaryError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// `None` for a file that does not exist (a run that stopped before writing it).
fn optional<T>(read: Result<T, SummaryError>) -> Result<Option<T>, SummaryError> {
    match read {
        Ok(v) => Ok(Some(v)),
        Err(SummaryError::Read { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

fn float(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn number(v: &Value) -> String {
    v.as_i64()
        .map_or_else(|| String::from("?"), |n| n.to_string())
}

fn text(v: &Value) -> String {
    v.as_str().unwrap_or("?").to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir_with(tag: &str, files: &[(&str, &str)]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("drysim-summary-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for (name, body) in files {
            std::fs::write(dir.join(name), body).unwrap();
        }
        dir
    }

    #[test]
    fn summary_reports_the_files_numbers_and_shares_of_the_total() {
        let dir = dir_with(
            "complete",
            &[
                (
                    "run.json",
                    r#"{"status":"completed","exit_code":0,"steps_completed":3,
                   "timings":{"pnm":1.0,"dem":3.0,"total":4.0},
                   "peer_timings":{"dem-proc":{"relax":2.0}}}"#,
                ),
                (
                    "damage.json",
                    r#"{"bonds_broken":2,"bonds_initiated":10,"damage_percent":20.0,
                   "broken_tension":1,"broken_shear":1,"broken_mode_unknown":0,
                   "max_capillary_force_n":1e-4,"max_bond_utilisation":1.0,
                   "max_bond_utilisation_saturation":0.5,"strengths":"scaled"}"#,
                ),
                (
                    "drying.csv",
                    "step,time_s,saturation,clusters\n0,0e0,1e0,1\n2,7.2e3,2.5e-1,1\n",
                ),
            ],
        );
        let s = summarise(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(
            s.contains("(completed, 3 coupling steps, exit code 0)"),
            "{s}"
        );
        assert!(
            s.contains("2.000 h to saturation 0.250 (2 drying steps)"),
            "{s}"
        );
        assert!(
            s.contains("2 of 10 bonds broken (20.0 %: tension 1, shear 1"),
            "{s}"
        );
        assert!(
            s.contains("dem 3.00 s (75.0 %), pnm 1.00 s (25.0 %)"),
            "{s}"
        );
        assert!(s.contains("relax 2.00 s (50.0 %)"), "{s}");
    }

    #[test]
    fn a_run_that_stopped_before_damage_and_drying_is_summarised() {
        // A peer that stopped wrote no timings.json: the exchange was not measured (null).
        let dir = dir_with(
            "stopped",
            &[(
                "run.json",
                r#"{"status":"failed","exit_code":5,"steps_completed":0,
                   "timings":{"total":0.5,"startup":0.25,"exchange":null}}"#,
            )],
        );
        let s = summarise(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(s.contains("(failed, 0 coupling steps, exit code 5)"), "{s}");
        assert!(!s.contains("damage"), "{s}");
        assert!(
            s.contains("startup 0.25 s (50.0 %), exchange not measured"),
            "{s}"
        );
        assert!(!s.contains("NaN"), "{s}");
    }

    #[test]
    fn a_broken_run_json_is_named() {
        let dir = dir_with("broken", &[("run.json", "{not json")]);
        let e = summarise(&dir).unwrap_err();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(matches!(e, SummaryError::Json { .. }), "{e}");
        assert!(e.to_string().contains("run.json"), "{e}");
    }
}
