//! The drying results both `pnm-proc dry` and the coupled `pnm-proc serve` write: `drying.csv`
//! (streamed, one flushed row per drying step, so a run that dies keeps its rows),
//! `profiles.csv` and the PNG plots.

use pnm::drying::{Dryer, DryingNetwork, ProfileRecorder, Slices, StepRecord};
use results::plot::{line_plot, PlotError, Series};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Header of `drying.csv`.
pub const DRYING_HEADER: &str =
    "step,time_s,saturation,evaporation_rate_kg_s,clusters,mlc_ratio,invaded_pore";

/// Row 0 of `drying.csv`: the initial state, no pore invaded yet, the initial rate.
pub fn initial_record(dryer: &Dryer) -> StepRecord {
    StepRecord {
        step: 0,
        time: 0.0,
        dt: 0.0,
        invaded_pore: u32::MAX,
        evaporation_rate: dryer.evaporation_rate(),
        saturation: dryer.saturation(),
        clusters: dryer.cluster_count(),
        mlc_ratio: dryer.mlc_ratio(),
    }
}

/// `drying.csv`, written row by row; the rows are also kept for the plots.
pub struct DryingTable {
    out: BufWriter<File>,
    records: Vec<StepRecord>,
}

impl DryingTable {
    /// Creates the file with its header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{DRYING_HEADER}")?;
        out.flush()?;
        Ok(Self {
            out,
            records: Vec::new(),
        })
    }

    /// The rows written so far.
    pub fn records(&self) -> &[StepRecord] {
        &self.records
    }

    /// Appends one row (invaded pore -1 for the initial state) and flushes it.
    pub fn push(&mut self, r: &StepRecord) -> std::io::Result<()> {
        self.records.push(*r);
        let invaded = if r.invaded_pore == u32::MAX {
            -1
        } else {
            i64::from(r.invaded_pore)
        };
        writeln!(
            self.out,
            "{},{:e},{:e},{:e},{},{:e},{}",
            r.step, r.time, r.saturation, r.evaporation_rate, r.clusters, r.mlc_ratio, invaded
        )?;
        self.out.flush()
    }
}

/// Writes `profiles.csv`: the slice saturations when S first fell to each target.
pub fn write_profiles_csv(
    path: &Path,
    profiles: &ProfileRecorder,
    slices: &Slices,
    net: &DryingNetwork,
) -> std::io::Result<()> {
    let mut s = String::from(
        "target_saturation,saturation,time_s,slice,slice_height_m,normalized_height,slice_saturation\n",
    );
    for p in &profiles.profiles {
        for (k, sat) in p.slices.iter().enumerate() {
            let h = slices.height[k];
            let _ = writeln!(
                s,
                "{},{:e},{:e},{},{:e},{:e},{:e}",
                p.target,
                p.saturation,
                p.time,
                k + 1,
                h,
                (h - slices.bottom) / net.height,
                sat
            );
        }
    }
    std::fs::write(path, s)
}

/// `drying_rate.png`, `saturation_time.png`, `mlc_ratio.png` and `profiles.png` in `out`.
pub fn plot_all(
    out: &Path,
    records: &[StepRecord],
    profiles: &ProfileRecorder,
    slices: &Slices,
    net: &DryingNetwork,
) -> Result<(), PlotError> {
    // Rate vs saturation: each interval's rate drawn at the saturation it started from.
    let rate: Series = records
        .windows(2)
        .map(|w| (w[0].saturation, w[1].evaporation_rate * 1e6 * 3600.0))
        .collect();
    line_plot(
        &out.join("drying_rate.png"),
        "Drying rate",
        "network saturation (-)",
        "evaporation rate (mg/h)",
        &[("rate".into(), rate)],
    )?;
    let sat: Series = records
        .iter()
        .map(|r| (r.time / 3600.0, r.saturation))
        .collect();
    line_plot(
        &out.join("saturation_time.png"),
        "Saturation over time",
        "time (h)",
        "network saturation (-)",
        &[("S".into(), sat)],
    )?;
    let mlc: Series = records
        .iter()
        .map(|r| (r.time / 3600.0, r.mlc_ratio))
        .collect();
    line_plot(
        &out.join("mlc_ratio.png"),
        "Main liquid cluster ratio",
        "time (h)",
        "MLC volume / liquid volume (-)",
        &[("MLC".into(), mlc)],
    )?;
    let prof: Vec<(String, Series)> = profiles
        .profiles
        .iter()
        .map(|p| {
            let s = p
                .slices
                .iter()
                .zip(&slices.height)
                .map(|(&sat, &h)| (sat, (h - slices.bottom) / net.height))
                .collect();
            (format!("S = {:.1}", p.target), s)
        })
        .collect();
    line_plot(
        &out.join("profiles.png"),
        "Saturation profiles (bottom-up slices)",
        "slice saturation (-)",
        "normalized height (-)",
        &prof,
    )
}
