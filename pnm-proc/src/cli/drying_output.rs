//! The drying results both `pnm-proc dry` and the coupled `pnm-proc serve` write: `drying.csv`
//! (streamed, one flushed row per drying step, so a run that dies keeps its rows),
//! `profiles.csv` and the PNG plots. Both tables are [`output::CsvTable`]s of the row types
//! here; their numbers keep the `{:e}` form the files have always had.

use crate::error::Error;
use output::plot::{line_plot, PlotError, Series};
use output::CsvTable;
use pnm::drying::{Dryer, DryingNetwork, ProfileRecorder, Slices, StepRecord};
use serde::{Serialize, Serializer};
use std::path::Path;

/// Writes a number as `{:e}` (`0e0`, `2.5e-5`), the form of the drying tables.
fn scientific<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(&format_args!("{v:e}"))
}

/// Writes a number as `{}` (`0.9`).
fn plain<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(v)
}

/// Writes a pore id, `-1` for none.
fn pore_or_minus_one<S: Serializer>(v: &Option<u32>, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_i64(v.map_or(-1, i64::from))
}

/// One row of `drying.csv`: row 0 is the initial state, row k the state right after the k-th
/// pore emptied, with the total evaporation rate during the interval that ended there.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DryingRow {
    /// Drying step (0 for the initial state).
    pub step: usize,
    /// Time, s.
    #[serde(serialize_with = "scientific")]
    pub time_s: f64,
    /// Network saturation.
    #[serde(serialize_with = "scientific")]
    pub saturation: f64,
    /// Total evaporation rate, kg/s (the initial rate in row 0).
    #[serde(serialize_with = "scientific")]
    pub evaporation_rate_kg_s: f64,
    /// Liquid clusters.
    pub clusters: usize,
    /// Main liquid cluster volume / liquid volume.
    #[serde(serialize_with = "scientific")]
    pub mlc_ratio: f64,
    /// The pore that emptied; none (written `-1`) in row 0.
    #[serde(serialize_with = "pore_or_minus_one")]
    pub invaded_pore: Option<u32>,
    /// Liquid mass the state transfers of two-way coupling booked so far, kg (signed,
    /// cumulative; 0 in one-way runs and `pnm-proc dry`): initial = remaining + evaporated +
    /// this (model.md section 9).
    #[serde(serialize_with = "scientific")]
    pub liquid_adjustment_kg: f64,
    /// Pores created plus removed by the network updates since the previous row (two-way
    /// coupling; 0 otherwise).
    pub topology_changes: u64,
}

impl DryingRow {
    /// Row 0: the dryer's initial state, no pore invaded yet, the initial rate.
    pub fn initial(dryer: &Dryer) -> Self {
        Self {
            step: 0,
            time_s: 0.0,
            saturation: dryer.saturation(),
            evaporation_rate_kg_s: dryer.evaporation_rate(),
            clusters: dryer.cluster_count(),
            mlc_ratio: dryer.mlc_ratio(),
            invaded_pore: None,
            liquid_adjustment_kg: dryer.liquid_adjustment_mass(),
            topology_changes: 0,
        }
    }
}

impl From<&StepRecord> for DryingRow {
    fn from(r: &StepRecord) -> Self {
        Self {
            step: r.step,
            time_s: r.time,
            saturation: r.saturation,
            evaporation_rate_kg_s: r.evaporation_rate,
            clusters: r.clusters,
            mlc_ratio: r.mlc_ratio,
            invaded_pore: Some(r.invaded_pore),
            liquid_adjustment_kg: 0.0,
            topology_changes: 0,
        }
    }
}

/// `drying.csv`, written row by row; the rows are also kept for the plots.
pub struct DryingTable {
    table: CsvTable<DryingRow>,
    rows: Vec<DryingRow>,
}

impl DryingTable {
    /// Creates the file with its header and row 0, the initial state of `dryer`.
    pub fn create(path: &Path, dryer: &Dryer) -> Result<Self, Error> {
        let mut table = Self {
            table: CsvTable::create(path)?,
            rows: Vec::new(),
        };
        table.push_row(DryingRow::initial(dryer))?;
        Ok(table)
    }

    /// The rows written so far.
    pub fn rows(&self) -> &[DryingRow] {
        &self.rows
    }

    /// Appends the row of one drying step and flushes it.
    pub fn push(&mut self, r: &StepRecord) -> Result<(), Error> {
        self.push_row(r.into())
    }

    /// Appends the row of one drying step of a two-way run: with the cumulative ledger
    /// `liquid_adjustment_kg` and the `topology_changes` since the previous row.
    pub fn push_two_way(
        &mut self,
        r: &StepRecord,
        liquid_adjustment_kg: f64,
        topology_changes: u64,
    ) -> Result<(), Error> {
        self.push_row(DryingRow {
            liquid_adjustment_kg,
            topology_changes,
            ..r.into()
        })
    }

    /// Appends `row` and flushes it (a row saved in a checkpoint).
    pub fn push_row(&mut self, row: DryingRow) -> Result<(), Error> {
        self.table.push(&row)?;
        self.rows.push(row);
        Ok(())
    }
}

/// One row of `profiles.csv`: the saturation of one slice when the network saturation first
/// fell to a target.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ProfileRow {
    /// The target saturation (0.9, 0.8, ...).
    #[serde(serialize_with = "plain")]
    pub target_saturation: f64,
    /// The network saturation of the recorded state.
    #[serde(serialize_with = "scientific")]
    pub saturation: f64,
    /// Its time, s.
    #[serde(serialize_with = "scientific")]
    pub time_s: f64,
    /// Slice number, 1 at the bottom.
    pub slice: usize,
    /// Height of the slice, m.
    #[serde(serialize_with = "scientific")]
    pub slice_height_m: f64,
    /// Height above the aggregate's bottom over the aggregate height.
    #[serde(serialize_with = "scientific")]
    pub normalized_height: f64,
    /// Saturation of the slice.
    #[serde(serialize_with = "scientific")]
    pub slice_saturation: f64,
}

/// Writes `profiles.csv`: the slice saturations when S first fell to each target.
pub fn write_profiles_csv(
    path: &Path,
    profiles: &ProfileRecorder,
    slices: &Slices,
    net: &DryingNetwork,
) -> Result<(), Error> {
    let mut table = CsvTable::<ProfileRow>::create(path)?;
    for p in &profiles.profiles {
        for (k, &sat) in p.slices.iter().enumerate() {
            let h = slices.height[k];
            table.push(&ProfileRow {
                target_saturation: p.target,
                saturation: p.saturation,
                time_s: p.time,
                slice: k + 1,
                slice_height_m: h,
                normalized_height: (h - slices.bottom) / net.height,
                slice_saturation: sat,
            })?;
        }
    }
    Ok(())
}

/// `drying_rate.png`, `saturation_time.png`, `mlc_ratio.png` and `profiles.png` in `out`.
pub fn plot_all(
    out: &Path,
    rows: &[DryingRow],
    profiles: &ProfileRecorder,
    slices: &Slices,
    net: &DryingNetwork,
) -> Result<(), PlotError> {
    // Rate vs saturation: each interval's rate drawn at the saturation it started from.
    let rate: Series = rows
        .windows(2)
        .map(|w| (w[0].saturation, w[1].evaporation_rate_kg_s * 1e6 * 3600.0))
        .collect();
    line_plot(
        &out.join("drying_rate.png"),
        "Drying rate",
        "network saturation (-)",
        "evaporation rate (mg/h)",
        &[("rate".into(), rate)],
    )?;
    let sat: Series = rows
        .iter()
        .map(|r| (r.time_s / 3600.0, r.saturation))
        .collect();
    line_plot(
        &out.join("saturation_time.png"),
        "Saturation over time",
        "time (h)",
        "network saturation (-)",
        &[("S".into(), sat)],
    )?;
    let mlc: Series = rows
        .iter()
        .map(|r| (r.time_s / 3600.0, r.mlc_ratio))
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The rows are written exactly as the former hand-formatted lines
    /// (`{},{:e},{:e},{:e},{},{:e},{}` and `{},{:e},{:e},{},{:e},{:e},{:e}`), drying rows with
    /// the two columns of two-way coupling appended (`,{:e},{}`).
    #[test]
    fn rows_keep_the_former_text() {
        let row = DryingRow {
            step: 12,
            time_s: 3601.25,
            saturation: 0.1 + 0.2,
            evaporation_rate_kg_s: 2.5e-11,
            clusters: 3,
            mlc_ratio: 1.0,
            invaded_pore: Some(41),
            liquid_adjustment_kg: -1.5e-12,
            topology_changes: 4,
        };
        let fields = output::table::fields_of(&row).unwrap();
        let line = format!(
            "{},{:e},{:e},{:e},{},{:e},{},{:e},{}",
            12,
            3601.25,
            0.1 + 0.2,
            2.5e-11,
            3,
            1.0,
            41,
            -1.5e-12,
            4
        );
        assert_eq!(fields.join(","), line);
        let initial = DryingRow {
            invaded_pore: None,
            time_s: 0.0,
            ..row
        };
        assert!(output::table::fields_of(&initial)
            .unwrap()
            .join(",")
            .ends_with(",-1,-1.5e-12,4"));
        assert_eq!(
            output::table::header_of(&row).unwrap().join(","),
            "step,time_s,saturation,evaporation_rate_kg_s,clusters,mlc_ratio,invaded_pore,liquid_adjustment_kg,topology_changes"
        );
        let profile = ProfileRow {
            target_saturation: 0.7000000000000001,
            saturation: 0.69,
            time_s: 100.0,
            slice: 2,
            slice_height_m: 1e-3,
            normalized_height: 0.25,
            slice_saturation: 0.0,
        };
        let line = format!(
            "{},{:e},{:e},{},{:e},{:e},{:e}",
            0.7000000000000001, 0.69, 100.0, 2, 1e-3, 0.25, 0.0
        );
        assert_eq!(output::table::fields_of(&profile).unwrap().join(","), line);
        assert_eq!(
            output::table::header_of(&profile).unwrap().join(","),
            "target_saturation,saturation,time_s,slice,slice_height_m,normalized_height,slice_saturation"
        );
    }
}
