//! The network built straight into its file: what `pnm-proc network` runs, so that a 1e6-sphere
//! network (6.7 M pores, 13.3 M throats, 2.2 GB as [`PoreNetwork`]) is never held whole.
//!
//! [`triangulate`] makes the layout and the triangulation; [`write_network`] turns the
//! triangulation into the build's [`Plan`](super::build) (its vertex ids, the pores' throat
//! slots and the throat list), drops the triangulation, then runs the build's pore and throat
//! passes (the same kernels, chunk by chunk) and encodes each chunk on its worker thread
//! straight into `network.bin` (`binary::PartWriter`), gathering the statistics as it goes.
//! The file is the one [`PoreNetwork::write_binary`] writes for the network
//! [`build::build_timed`](super::build::build_timed) returns, byte for byte (tested), so it
//! reads back to that network bit for bit. What stays in memory through the throat pass: the
//! plan (28 B per pore, 12 B per throat), the pore positions (24 B per pore), the statistics'
//! samples (25 B per main throat, 9 B per pore) and one round of chunks.

use super::binary::{PartWriter, Tail};
use super::build::{
    emit, finish, side_by_side, Chunk, Collect, Parts, Plan, Sink, StageTimings, CHUNK,
};
use super::layout::Layout;
use super::statistics::{Accumulator, Totals};
use super::{NetworkError, NetworkStatistics, Pore, PoreNetwork, Throat};
use protocol::packing::Packing;
use run_config::NetworkConfig;
use std::path::Path;
use std::time::Instant;

/// The layout and triangulation of a packing, the first part of the build.
pub struct Triangulated {
    layout: Layout,
    triangulation: geometry::Triangulation,
    timings: StageTimings,
    start: Instant,
}

/// What [`write_network`] wrote: the sizes, statistics and box of the network, and the network
/// itself if it was asked to keep it.
#[derive(Debug)]
pub struct Written {
    /// Number of pores.
    pub pores: usize,
    /// Number of throats.
    pub throats: usize,
    /// The statistics of [`PoreNetwork::statistics`], bit for bit.
    pub statistics: NetworkStatistics,
    /// Stage times; `pores` and `throats` include encoding and writing their part of the file.
    pub timings: StageTimings,
    /// Lower box corner (m).
    pub box_min: [f64; 3],
    /// Upper box corner (m).
    pub box_max: [f64; 3],
    /// Bottom of the main aggregate (m).
    pub aggregate_bottom: f64,
    /// Boundary-layer thickness used (m).
    pub boundary_layer_thickness: f64,
    /// Floor of the throat lengths (m).
    pub min_throat_length: f64,
    /// Sphere ids without a power cell, sorted.
    pub hidden_spheres: Vec<u32>,
    /// The network, when `keep` said so (for the exports).
    pub network: Option<PoreNetwork>,
}

/// Layout and triangulation of `packing` (and its boundary layer from `bl_source`, the main
/// packing when `None`, if `cfg.boundary_layer`), timed.
pub fn triangulate(
    packing: &Packing,
    cfg: &NetworkConfig,
    bl_source: Option<&Packing>,
) -> Result<Triangulated, NetworkError> {
    let start = Instant::now();
    let (lay, triangulation, timings) =
        super::build::layout_and_triangulate(packing, cfg, bl_source)?;
    Ok(Triangulated {
        layout: lay,
        triangulation,
        timings,
        start,
    })
}

/// Builds the network of `tri` on up to `threads` threads (bit-identical for every count) and
/// writes it to `path` as it goes (the bytes of [`PoreNetwork::write_binary`]; through
/// `<path>.part`, renamed at the end). `keep(pores)`, asked once the number of pores is known,
/// says whether to return the network as well.
pub fn write_network(
    tri: Triangulated,
    cfg: &NetworkConfig,
    threads: usize,
    path: &Path,
    keep: &dyn Fn(usize) -> bool,
) -> Result<Written, NetworkError> {
    write_in_chunks(tri, cfg, (threads, CHUNK), path, keep)
}

/// [`write_network`] in rounds of `rounds.1` items per thread.
pub(crate) fn write_in_chunks(
    tri: Triangulated,
    cfg: &NetworkConfig,
    rounds: (usize, usize),
    path: &Path,
    keep: &dyn Fn(usize) -> bool,
) -> Result<Written, NetworkError> {
    let threads = rounds.0;
    let Triangulated {
        layout: lay,
        triangulation,
        mut timings,
        start,
    } = tri;
    let t = Instant::now();
    let plan = Plan::new(&triangulation.cells, lay.spheres.len() as u32, threads);
    let hidden = triangulation.hidden;
    // The cells are not needed past the plan (32 B each: 0.2 GB at 1e6 spheres).
    drop(triangulation.cells);
    timings.plan = t.elapsed().as_secs_f64();
    timings.throats = timings.plan;
    let (pores, throats) = (plan.pores(), plan.throats());
    let mut sink = FileSink {
        out: PartWriter::create(path)?,
        statistics: Accumulator::new(),
        kept: keep(pores).then(Collect::default),
        pores_left: pores,
        throats,
    };
    let tally = emit(&lay, plan, cfg, &mut timings, rounds, &mut sink)?;
    let t = Instant::now();
    let mut hidden_spheres = hidden.clone();
    hidden_spheres.sort_unstable();
    let FileSink {
        out,
        statistics,
        kept,
        ..
    } = sink;
    // The file's tail (its write blocks on the disk) beside the statistics' summaries.
    let tail = || {
        out.finish(&Tail {
            spheres: &lay.spheres,
            main_sphere_count: lay.main_count as u32,
            box_min: lay.box_min,
            box_max: lay.box_max,
            aggregate_bottom: lay.aggregate_bottom,
            aggregate_height: lay.aggregate_height,
            boundary_layer_thickness: lay.bl_thickness,
            hidden_spheres: &hidden_spheres,
            min_throat_length: tally.min_length,
            floored_lengths: tally.floored_lengths,
            degenerate_cells: tally.degenerate_cells,
            entry_radius_counts: tally.counts,
        })
    };
    let summarize = || {
        statistics.finish(
            &Totals {
                spheres: &lay.spheres,
                main_sphere_count: lay.main_count as u32,
                hidden_spheres: hidden_spheres.len(),
                box_min: lay.box_min,
                box_max: lay.box_max,
                aggregate_height: lay.aggregate_height,
                entry_radius_counts: tally.counts,
                floored_lengths: tally.floored_lengths,
                degenerate_cells: tally.degenerate_cells,
            },
            threads,
        )
    };
    let (written, statistics) = side_by_side(threads > 1, tail, summarize);
    written?;
    timings.statistics = t.elapsed().as_secs_f64();
    let network = kept.map(|c| {
        finish(
            &lay,
            Parts {
                pores: c.pores,
                throats: c.throats,
                hidden: &hidden,
                min_length: tally.min_length,
                floored_lengths: tally.floored_lengths,
                degenerate_cells: tally.degenerate_cells,
                counts: tally.counts,
            },
        )
    });
    timings.total = start.elapsed().as_secs_f64();
    Ok(Written {
        pores,
        throats,
        statistics,
        timings,
        box_min: lay.box_min,
        box_max: lay.box_max,
        aggregate_bottom: lay.aggregate_bottom,
        boundary_layer_thickness: lay.bl_thickness,
        min_throat_length: tally.min_length,
        hidden_spheres,
        network,
    })
}

/// The file sink: the encoded chunks into the file, the items into the statistics (and into a
/// kept network when asked).
struct FileSink {
    out: PartWriter,
    statistics: Accumulator,
    kept: Option<Collect>,
    /// Pores still to come (the throats' length follows the last).
    pores_left: usize,
    throats: usize,
}

impl Sink for FileSink {
    fn encodes(&self) -> bool {
        true
    }
    fn begin(&mut self, pores: usize, throats: usize) -> Result<(), NetworkError> {
        self.statistics.reserve(pores, throats);
        if let Some(kept) = &mut self.kept {
            kept.begin(pores, throats)?;
        }
        self.out.length(pores)
    }
    fn pores(&mut self, chunk: &Chunk<Pore>) -> Result<(), NetworkError> {
        self.out.bytes(&chunk.encoded)?;
        self.statistics.pores(&chunk.items);
        self.pores_left -= chunk.items.len();
        if self.pores_left == 0 {
            self.out.length(self.throats)?;
        }
        match &mut self.kept {
            Some(kept) => kept.pores(chunk),
            None => Ok(()),
        }
    }
    fn throats(&mut self, chunk: &Chunk<Throat>) -> Result<(), NetworkError> {
        self.out.bytes(&chunk.encoded)?;
        self.statistics.throats(&chunk.items);
        match &mut self.kept {
            Some(kept) => kept.throats(chunk),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::build::build_timed_with_threads;
    use crate::network::fixtures::relaxed_random_packing;

    fn tempdir(tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("drysim-stream-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// The streamed file is byte for byte the file of the network built in memory, for 1 and
    /// 2 threads and for rounds of 1e6 (one round), 1000 and 7 items (many rounds, ranges that
    /// do not divide the pores or throats); it reads back to that network; the statistics and
    /// the kept network are those of the network in memory; with and without a boundary layer.
    #[test]
    fn streamed_file_is_the_file_of_the_network_in_memory() {
        let dir = tempdir("same");
        let packing = relaxed_random_packing(300, [3e-3, 3e-3, 4.5e-3], 0.45, 300, 300);
        for boundary_layer in [true, false] {
            let cfg = NetworkConfig {
                boundary_layer,
                ..NetworkConfig::default()
            };
            let (net, _) = build_timed_with_threads(&packing, &cfg, None, 1).unwrap();
            let expected = crate::network::binary::to_bytes(&net).unwrap();
            for (threads, chunk) in [(1, 1_000_000), (2, 1000), (2, 7), (1, 7)] {
                let path = dir.join(format!("{boundary_layer}-{threads}-{chunk}.bin"));
                let tri = triangulate(&packing, &cfg, None).unwrap();
                let written =
                    write_in_chunks(tri, &cfg, (threads, chunk), &path, &|_| true).unwrap();
                let bytes = std::fs::read(&path).unwrap();
                assert!(bytes == expected, "{boundary_layer} {threads} {chunk}");
                assert!(!path.with_extension("bin.part").exists());
                assert_eq!(PoreNetwork::read_binary(&path).unwrap(), net);
                assert_eq!(written.statistics, net.statistics());
                assert_eq!(written.network.as_ref(), Some(&net));
                assert_eq!(
                    (written.pores, written.throats),
                    (net.pores.len(), net.throats.len())
                );
                assert_eq!(written.hidden_spheres, net.hidden_spheres);
                assert_eq!(written.min_throat_length, net.min_throat_length);
            }
            // Not kept: the same file, no network returned; `keep` sees the pore count.
            let path = dir.join("not-kept.bin");
            let tri = triangulate(&packing, &cfg, None).unwrap();
            let asked = std::cell::Cell::new(0);
            let written = write_network(tri, &cfg, 2, &path, &|n| {
                asked.set(n);
                false
            })
            .unwrap();
            assert_eq!(asked.get(), net.pores.len());
            assert!(written.network.is_none());
            assert!(std::fs::read(&path).unwrap() == expected);
            assert_eq!(written.statistics, net.statistics());
        }
        let _ = std::fs::remove_dir_all(dir);
    }

    /// A file that cannot be created is an I/O error naming it, and an earlier file at the
    /// path is left as it was.
    #[test]
    fn unwritable_path_is_an_io_error() {
        let dir = tempdir("unwritable");
        let packing = relaxed_random_packing(50, [3e-3, 3e-3, 4.5e-3], 0.4, 5, 100);
        let cfg = NetworkConfig::default();
        let tri = triangulate(&packing, &cfg, None).unwrap();
        let path = dir.join("missing-dir").join("network.bin");
        match write_network(tri, &cfg, 1, &path, &|_| false) {
            Err(NetworkError::Io { path: p, .. }) => {
                assert!(
                    p.to_string_lossy().contains("missing-dir"),
                    "{}",
                    p.display()
                )
            }
            other => panic!("{other:?}"),
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}
