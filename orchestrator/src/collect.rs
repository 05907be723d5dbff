//! The end of every run, whatever ended it: the peers' result files are gathered into the
//! results directory and the VTK frames listed in `.pvd` series ParaView opens as time series.
//!
//! - `pnm-proc/drying.csv`, `pnm-proc/profiles.csv` -> `drying.csv`, `profiles.csv`;
//! - `pnm-proc/*.png` -> `plots/`;
//! - `<peer>/vtk/<kind>_<step>.vtp` -> `vtk/`, listed in `vtk/<kind>.pvd` with the drying time
//!   of the step (s) as the time value.
//!
//! Files are moved (same file system), never copied, so nothing is written twice; what a peer
//! did not write is simply absent.

use crate::history::StepPoint;
use output::{write_atomic, PolyData};
use protocol::frames::{parse_frame_file_name, FRAME_KINDS};
use std::collections::BTreeMap;
use std::path::Path;

/// What was gathered.
#[derive(Debug, Default)]
pub struct Collected {
    /// Files moved into the results directory.
    pub moved: usize,
    /// Frames per kind.
    pub frames: BTreeMap<String, usize>,
}

fn move_file(from: &Path, to: &Path, collected: &mut Collected) -> std::io::Result<()> {
    if !from.is_file() {
        return Ok(());
    }
    if let Some(dir) = to.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::rename(from, to)?;
    collected.moved += 1;
    Ok(())
}

/// Gathers the peers' outputs into `results` and writes the `.pvd` series.
pub fn gather(results: &Path, history: &[StepPoint]) -> std::io::Result<Collected> {
    let mut collected = Collected::default();
    let pnm = results.join("pnm-proc");
    for name in ["drying.csv", "profiles.csv"] {
        move_file(&pnm.join(name), &results.join(name), &mut collected)?;
    }
    if let Ok(entries) = std::fs::read_dir(&pnm) {
        for entry in entries.flatten() {
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "png") {
                move_file(
                    &path,
                    &results.join("plots").join(entry.file_name()),
                    &mut collected,
                )?;
            }
        }
    }
    let time_of: BTreeMap<u64, f64> = history
        .iter()
        .map(|h| (h.step.coupling_step, h.step.time_s))
        .collect();
    let vtk = results.join("vtk");
    let mut series: BTreeMap<&str, Vec<(u64, String)>> = BTreeMap::new();
    for (kind, process) in FRAME_KINDS {
        let dir = results.join(process).join("vtk");
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            match parse_frame_file_name(&name) {
                Some((k, step)) if k == kind => {
                    move_file(&entry.path(), &vtk.join(&name), &mut collected)?;
                    series.entry(kind).or_default().push((step, name));
                }
                _ => {}
            }
        }
    }
    for (_, process) in FRAME_KINDS {
        // Empty once its frames moved; a directory with anything else left stays.
        let _ = std::fs::remove_dir(results.join(process).join("vtk"));
    }
    for (kind, mut frames) in series {
        frames.sort();
        // Frames of steps that never completed (the run died inside the step) get the time of
        // the last completed step; they are still the peer's last state.
        let last_time = history.last().map_or(0.0, |h| h.step.time_s);
        let list: Vec<(f64, String)> = frames
            .iter()
            .map(|(step, name)| {
                (
                    time_of.get(step).copied().unwrap_or(last_time),
                    name.clone(),
                )
            })
            .collect();
        collected.frames.insert(kind.to_string(), list.len());
        write_atomic(
            &vtk.join(format!("{kind}.pvd")),
            PolyData::pvd(&list).as_bytes(),
        )?;
    }
    Ok(collected)
}
