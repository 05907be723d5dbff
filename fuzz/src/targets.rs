//! The fuzz targets: one per parser of outside input. Each takes arbitrary bytes, runs the
//! parser and what its caller does next with an accepted value, and panics only on a bug (an
//! accepted value that breaks a property the parser promises is a bug too). The returned
//! [`Outcome`] names how the input was accepted or refused.
//!
//! | target | outside input | code run |
//! |---|---|---|
//! | `config_toml` | the run configuration (every process) | `RunConfig::from_toml_str`, `PeerConfig::from_toml_str`, the round trip through `to_toml_string` |
//! | `packing_csv` | `packing.csv` (every process) | `Packing::from_csv`, the CSV round trip and the digest |
//! | `network_file` | `network.bin` read by `pnm-proc dry` | `binary::from_bytes`, then what `dry` does with it: `PnmSide::new`, a few drying steps, the forces and the step report |
//! | `protocol_messages` | every message received over shared memory | `handshake::check`, `validate::{start, pnm_command, vector_message, pnm_report, dem_report}`, the wire decoders |
//! | `checkpoint_file` | a checkpoint's state files read by `orchestrator run --resume` and the peers' `serve --resume` | `protocol::checkpoint::decode`, the encode round trip, `decode_payload` of the payload as a PNM side's state and as strings (bounded allocation) |
//! | `vtk_frame` | a results directory's `vtk/*.vtp` frames, read back for `plots/aggregate.png` | `PolyData::from_xml`, the write-read round trip |

use crate::engine::Outcome;
use geometry::random::SplitMix64;
use pnm::coupling::PnmSide;
use pnm::forces::ForceOptions;
use pnm::network::binary;
use pnm::network::{PoreNetwork, Region, ThroatId, VertexId, Wall};
use protocol::config::{ConfigError, PeerConfig};
use protocol::handshake;
use protocol::messages::{
    BondBreak, Control, DemReportHeader, Hello, PnmReport, Role, PROTOCOL_VERSION, UNITS_SI,
};
use protocol::packing::{Packing, PackingError};
use protocol::validate;
use protocol::ProtocolError;
use run_config::{DryingConfig, RunConfig};

/// A fuzz target.
pub struct Target {
    /// Name, also the corpus directory `fuzz/corpus/<name>/`.
    pub name: &'static str,
    /// The code under test.
    pub run: fn(&[u8]) -> Outcome,
    /// Tokens the engine inserts (keys, headers, magic bytes).
    pub dictionary: &'static [&'static [u8]],
    /// An edit that understands the format: decodes the input, changes one field, encodes it
    /// again (`None` when the input does not decode). Byte edits rarely get past a binary
    /// format's decoder; these reach the code behind it.
    pub structured: Option<StructuredEdit>,
}

/// See [`Target::structured`].
pub type StructuredEdit = fn(&[u8], &mut SplitMix64) -> Option<Vec<u8>>;

/// Every target, in the order they run.
pub const TARGETS: [Target; 6] = [
    Target {
        name: "config_toml",
        run: config_toml,
        dictionary: CONFIG_TOKENS,
        structured: None,
    },
    Target {
        name: "packing_csv",
        run: packing_csv,
        dictionary: &[
            b"id,x,y,z,radius\n",
            b",",
            b"\n",
            b"\r\n",
            b"NaN",
            b"-1",
            b"1e-3",
        ],
        structured: None,
    },
    Target {
        name: "network_file",
        run: network_file,
        dictionary: &[
            b"DRYSNET\0",
            &[1, 0, 0, 0],
            &[0xfc],
            &[0xfd],
            &[0xfe],
            &[0xfb],
        ],
        structured: Some(edit_network),
    },
    Target {
        name: "protocol_messages",
        run: protocol_messages,
        dictionary: &[
            &PROTOCOL_VERSION.to_le_bytes(),
            &UNITS_SI.to_le_bytes(),
            &[1, 0, 0, 0],
            &[2, 0, 0, 0],
        ],
        structured: None,
    },
    Target {
        name: "checkpoint_file",
        run: checkpoint_file,
        dictionary: &[
            b"DRYSIMCK",
            &[2, 0, 0, 0],
            &[4, 0, 0, 0],
            &[0xff, 0xff, 0xff, 0xff],
            &[0xfd, 0, 0, 0, 0, 0, 0, 0, 0x10],
        ],
        structured: Some(edit_checkpoint),
    },
    Target {
        name: "vtk_frame",
        run: vtk_frame,
        dictionary: &[
            b"<Piece NumberOfPoints=\"2\" NumberOfVerts=\"2\" NumberOfLines=\"1\">",
            b"<PointData>",
            b"</PointData>",
            b"<CellData>",
            b"</CellData>",
            b"<Points>",
            b"</Points>",
            b"<Lines>",
            b"</Lines>",
            b"<DataArray type=\"Float64\" Name=\"radius\" NumberOfComponents=\"1\" format=\"ascii\">",
            b"<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">",
            b"</DataArray>",
            b"NumberOfComponents=\"3\"",
            b" 1e300 ",
            b" -0e0 ",
            b" NaN ",
            b" 18446744073709551615 ",
        ],
        structured: None,
    },
];

/// The target called `name`.
pub fn by_name(name: &str) -> Option<&'static Target> {
    TARGETS.iter().find(|t| t.name == name)
}

const CONFIG_TOKENS: &[&[u8]] = &[
    b"[run]\n",
    b"[coupling]\n",
    b"[processes.pnm]\n",
    b"[processes.dem]\n",
    b"[packing]\n",
    b"[dem]\n",
    b"[network]\n",
    b"[drying]\n",
    b"[output]\n",
    b" = ",
    b"\n",
    b"\"",
    b"[",
    b"]",
    b"{",
    b"}",
    b"seed",
    b"max_steps",
    b"mode = \"two-way\"\n",
    b"particles",
    b"profile_slices",
    b"border_size",
    b"temperature_c",
    b"step_timeout_s",
    b"boundary_layer",
    b"box_size_m",
    b"= nan\n",
    b"= inf\n",
    b"= -1\n",
    b"= 0\n",
    b"= 1e308\n",
    b"= 18446744073709551615\n",
    b"= true\n",
    b"= []\n",
    b"= \"\"\n",
];

fn config_class(e: &ConfigError) -> Outcome {
    match e {
        ConfigError::Io { .. } => "io".into(),
        // The parser's message names the key; its first word is enough of a class.
        // The parser's message, up to the first word that is not plain letters (a key, a
        // value, a number), is enough of a class.
        ConfigError::Parse { source, .. } => {
            let words: Vec<&str> = source
                .message()
                .split_whitespace()
                .take_while(|w| w.chars().all(|c| c.is_ascii_alphabetic()))
                .take(4)
                .collect();
            format!("parse:{}", words.join(" "))
        }
        ConfigError::Invalid { key, .. } => format!("invalid:{key}"),
    }
}

/// The run configuration: every process parses the whole file ([`RunConfig`]), a DEM of your
/// own the protocol's sections ([`PeerConfig`]). An accepted config must print as TOML that
/// reads back equal (the results directory records it so), and must be a valid peer config.
pub fn config_toml(data: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(data) else {
        return "not utf-8".into();
    };
    let peer = PeerConfig::from_toml_str(text);
    match RunConfig::from_toml_str(text) {
        Err(e) => {
            assert!(!e.to_string().is_empty());
            config_class(&e)
        }
        Ok(cfg) => {
            let printed = cfg.to_toml_string();
            let back = RunConfig::from_toml_str(&printed).unwrap_or_else(|e| {
                panic!("an accepted config prints as TOML it refuses: {e}\n{printed}")
            });
            assert!(
                back == cfg,
                "an accepted config does not read back equal:\n{printed}"
            );
            if let Err(e) = peer {
                panic!("RunConfig accepts what PeerConfig refuses: {e}");
            }
            "ok".into()
        }
    }
}

/// `packing.csv`: an accepted packing has finite spheres with positive radii, writes CSV that
/// reads back bit-identical with the same digest.
pub fn packing_csv(data: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(data) else {
        return "not utf-8".into();
    };
    match Packing::from_csv(text) {
        Err(e) => {
            let class = match e {
                PackingError::Io { .. } => "io",
                PackingError::Empty => "empty",
                PackingError::WrongHeader { .. } => "header",
                PackingError::WrongFieldCount { .. } => "fields",
                PackingError::NotANumber { field, .. } => field,
                PackingError::IdOutOfOrder { .. } => "id",
                PackingError::NotFinite { .. } => "not finite",
                PackingError::NonPositiveRadius { .. } => "radius",
                PackingError::NoSpheres => "no spheres",
            };
            format!("err:{class}")
        }
        Ok(packing) => {
            assert!(!packing.is_empty());
            for s in packing.spheres() {
                assert!(
                    s.centre.iter().all(|c| c.is_finite())
                        && s.radius.is_finite()
                        && s.radius > 0.0
                );
            }
            let back =
                Packing::from_csv(&packing.to_csv()).expect("an accepted packing round-trips");
            assert_eq!(back, packing);
            assert_eq!(back.digest(), packing.digest());
            let (lo, hi) = packing.extents();
            assert!(
                (0..3).all(|k| lo[k] <= hi[k]),
                "extents of an accepted packing"
            );
            format!("ok:{}", packing.len().min(4))
        }
    }
}

/// Drying steps the network target runs on an accepted network (a few: the point is that the
/// dryer and the forces accept what the reader accepted, not to dry it).
const NETWORK_STEPS: usize = 3;

/// `network.bin` as `pnm-proc dry` reads it: the file format, then the dryer and the forces on
/// what it accepted. Every refusal must be an error, never a panic.
pub fn network_file(data: &[u8]) -> Outcome {
    let net = match binary::from_bytes(data) {
        Err(e) => {
            let text = e.to_string();
            return format!(
                "format:{}",
                text.split_whitespace()
                    .take(2)
                    .collect::<Vec<_>>()
                    .join(" ")
            );
        }
        Ok(net) => net,
    };
    let mut side = match PnmSide::new(net, &DryingConfig::default(), ForceOptions::default()) {
        Err(e) => {
            return format!(
                "dryer:{}",
                e.to_string().split(':').next().unwrap_or_default()
            )
        }
        Ok(side) => side,
    };
    for _ in 0..NETWORK_STEPS {
        if side.dryer().is_dry() {
            break;
        }
        if let Err(e) = side.drain(f64::MIN_POSITIVE) {
            return format!(
                "drain:{}",
                e.to_string().split(':').next().unwrap_or_default()
            );
        }
    }
    match side.forces() {
        Err(e) => format!(
            "forces:{}",
            e.to_string().split(':').next().unwrap_or_default()
        ),
        Ok(forces) => {
            assert_eq!(
                forces.forces.main.len(),
                3 * side.network().main_sphere_count as usize,
                "one force per main sphere"
            );
            let _report = side.report(0, &forces);
            "ok".into()
        }
    }
}

/// Values that break range checks of floats.
const BAD_FLOATS: [f64; 8] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    -1.0,
    0.0,
    -0.0,
    1e308,
    5e-324,
];

/// Indices around the ends of a table of `len` entries, and beyond.
fn index_near(len: usize, rng: &mut SplitMix64) -> u32 {
    let len = len as u32;
    match rng.below(5) {
        0 => len,
        1 => len.wrapping_add(1),
        2 => u32::MAX,
        3 => len.saturating_sub(1),
        _ => rng.below(len.max(1) as usize) as u32,
    }
}

/// One edit of a decoded network (see [`Target::structured`]).
fn edit_network(input: &[u8], rng: &mut SplitMix64) -> Option<Vec<u8>> {
    let mut net: PoreNetwork = binary::from_bytes(input).ok()?;
    let bad = |rng: &mut SplitMix64| BAD_FLOATS[rng.below(BAD_FLOATS.len())];
    let (np, nt, ns) = (net.pores.len(), net.throats.len(), net.spheres.len());
    let vertex = |rng: &mut SplitMix64| {
        if rng.below(4) == 0 {
            VertexId::wall(Wall::TOP)
        } else {
            VertexId::sphere(index_near(ns, rng).min(VertexId::FIRST_WALL - 1))
        }
    };
    match rng.below(14) {
        0 => net.main_sphere_count = index_near(ns, rng),
        1 => {
            let keep = rng.below(ns + 1);
            net.spheres.truncate(keep);
        }
        2 => {
            let keep = rng.below(np + 1);
            net.pores.truncate(keep);
        }
        3 => {
            let keep = rng.below(nt + 1);
            net.throats.truncate(keep);
        }
        4 if nt > 0 => {
            let t = rng.below(nt);
            net.throats[t].pores[rng.below(2)] = index_near(np, rng);
        }
        5 if nt > 0 => {
            let t = rng.below(nt);
            net.throats[t].spheres[rng.below(3)] = vertex(rng);
        }
        6 if np > 0 => {
            let p = rng.below(np);
            net.pores[p].vertices[rng.below(4)] = vertex(rng);
        }
        7 if np > 0 => {
            let p = rng.below(np);
            net.pores[p].throats[rng.below(4)] = ThroatId::new(index_near(nt, rng));
        }
        8 if nt > 0 => {
            let th = &mut net.throats[rng.below(nt)];
            let v = bad(rng);
            match rng.below(7) {
                0 => th.entry_radius = v,
                1 => th.facet_area = v,
                2 => th.void_area = v,
                3 => th.length = v,
                4 => th.normal[rng.below(3)] = v,
                5 => th.cross_sections[rng.below(3)] = v,
                _ => th.contact_lines[rng.below(3)] = v,
            }
        }
        9 if np > 0 => {
            let pore = &mut net.pores[rng.below(np)];
            let v = bad(rng);
            match rng.below(4) {
                0 => pore.cell_volume = v,
                1 => pore.void_volume = v,
                2 => pore.position[rng.below(3)] = v,
                _ => pore.walls = rng.next_u64() as u8,
            }
        }
        10 if np > 0 => {
            let pore = &mut net.pores[rng.below(np)];
            if rng.below(2) == 0 {
                pore.ambient = !pore.ambient;
            } else {
                pore.region = match pore.region {
                    Region::Main => Region::BoundaryLayer,
                    Region::BoundaryLayer => Region::Main,
                };
            }
        }
        11 if ns > 0 => {
            let sphere = &mut net.spheres[rng.below(ns)];
            let v = bad(rng);
            match rng.below(3) {
                0 => sphere.radius = v,
                1 => sphere.centre[rng.below(3)] = v,
                _ => sphere.source_id = index_near(ns, rng),
            }
        }
        12 => {
            let v = bad(rng);
            match rng.below(6) {
                0 => net.aggregate_height = v,
                1 => net.aggregate_bottom = v,
                2 => net.box_min[rng.below(3)] = v,
                3 => net.box_max[rng.below(3)] = v,
                4 => net.boundary_layer_thickness = v,
                _ => net.min_throat_length = v,
            }
        }
        _ => net.hidden_spheres.push(index_near(ns, rng)),
    }
    binary::to_bytes(&net).ok()
}

/// Reads little-endian fields from the input, zeros once it is used up.
struct Wire<'a> {
    bytes: &'a [u8],
}

impl Wire<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.bytes.len());
        out[..n].copy_from_slice(&self.bytes[..n]);
        self.bytes = &self.bytes[n..];
        out
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    fn hello(&mut self) -> Hello {
        Hello {
            protocol_version: self.u32(),
            role: self.u32(),
            process_id: self.u32(),
            coupling_mode: self.u32(),
            particle_count: self.u64(),
            packing_digest: self.u64(),
            bond_count: self.u64(),
            units: self.u32(),
            capabilities: self.u32(),
        }
    }
    fn control(&mut self) -> Control {
        Control {
            command: self.u32(),
            coupling_mode: self.u32(),
            coupling_step: self.u64(),
            particle_count: self.u64(),
            bond_count: self.u64(),
        }
    }
    fn pnm_report(&mut self) -> PnmReport {
        PnmReport {
            coupling_step: self.u64(),
            drying_step: self.u64(),
            time_s: self.f64(),
            saturation: self.f64(),
            evaporation_rate: self.f64(),
            loaded_particles: self.u64(),
            force_mean: self.f64(),
            force_sd: self.f64(),
            force_max: self.f64(),
            force_min: self.f64(),
            finished: self.u32(),
            reserved: self.u32(),
        }
    }
    fn dem_report(&mut self) -> DemReportHeader {
        DemReportHeader {
            coupling_step: self.u64(),
            iterations: self.u64(),
            converged: self.u32(),
            reserved: self.u32(),
            unbalanced_force_ratio: self.f64(),
            max_bond_utilisation: self.f64(),
            intact_bonds: self.u64(),
            weakest_bond_strength_n: self.f64(),
        }
    }
    fn bond(&mut self) -> BondBreak {
        BondBreak {
            bond_id: self.u64(),
            particles: [self.u64(), self.u64()],
            mode: self.u32(),
            reserved: self.u32(),
            position: [self.f64(), self.f64(), self.f64()],
        }
    }
}

fn protocol_class(e: &ProtocolError) -> String {
    // The variant name is the class.
    format!("{e:?}")
        .split([' ', '(', '{'])
        .next()
        .unwrap_or_default()
        .to_string()
}

/// Every message a process receives, decoded from the input as the wire layout would give it,
/// through the check its receiver runs. What a check accepts must be what the receiver then
/// relies on: a Start carries the announced counts, a vector payload has 3N finite values, a
/// broken bond names existing particles and bonds.
pub fn protocol_messages(data: &[u8]) -> Outcome {
    // The first byte says, bit by bit, which expectations of the receiver are taken from the
    // message itself: random bytes almost never agree on a step or a count, and the checks
    // behind such an agreement would never run.
    let (agree, data) = data.split_first().map_or((0, data), |(a, rest)| (*a, rest));
    let agrees = |bit: u8| agree & (1 << bit) != 0;
    let mut wire = Wire { bytes: data };
    let mut classes = Vec::new();
    let mut class = |r: Result<(), ProtocolError>| {
        classes.push(match r {
            Ok(()) => "ok".to_string(),
            Err(e) => {
                assert!(!e.to_string().is_empty());
                let _ = e.exit_code();
                protocol_class(&e)
            }
        })
    };
    // Hello x 2 (orchestrator).
    let pnm = wire.hello();
    let mut dem = wire.hello();
    let (mut mode, mut digest) = (wire.u32(), wire.u64());
    if agrees(0) {
        (dem.particle_count, dem.packing_digest) = (pnm.particle_count, pnm.packing_digest);
        (dem.protocol_version, dem.units, dem.coupling_mode) =
            (pnm.protocol_version, pnm.units, pnm.coupling_mode);
        (mode, digest) = (pnm.coupling_mode, pnm.packing_digest);
    }
    let _ = Role::from_wire(pnm.role);
    class(handshake::check(&pnm, &dem, mode, digest).map(|accepted| {
        assert_eq!(accepted.particle_count, pnm.particle_count);
        assert!(accepted.particle_count > 0 && pnm.particle_count == dem.particle_count);
        assert_eq!(pnm.packing_digest, digest);
    }));
    // Start (both peers) and the PNM's commands.
    let start = wire.control();
    let (mut particles, mut bonds, mut next_step) = (wire.u64(), wire.u64(), wire.u64());
    // The first step (0, or the checkpointed one on resume) reuses `next_step`'s bytes, so the
    // committed inputs decode as before.
    let mut first_step = next_step;
    if agrees(1) {
        (particles, bonds, mode) = (start.particle_count, start.bond_count, start.coupling_mode);
        first_step = start.coupling_step;
    }
    class(
        validate::start(&start, particles, mode, Some(bonds), first_step).map(|()| {
            assert_eq!((start.particle_count, start.bond_count), (particles, bonds));
            assert_eq!(start.coupling_step, first_step);
        }),
    );
    let command = wire.control();
    if agrees(2) {
        next_step = command.coupling_step;
    }
    class(validate::pnm_command(&command, next_step).map(|_| ()));
    // Forces and positions: a header, a particle count, then the rest of the input as values.
    let mut expected_step = wire.u64();
    let mut header = (wire.u64(), wire.u64());
    let particles = wire.u64();
    if agrees(3) {
        header = (expected_step, particles);
    }
    let tail = wire.bytes;
    let values: Vec<f64> = tail
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
        .collect();
    class(
        validate::vector_message("forces", expected_step, particles, header, &values).map(|()| {
            assert_eq!(values.len() as u128, u128::from(particles) * 3);
            assert!(values.iter().all(|v| v.is_finite()));
        }),
    );
    // Reports (orchestrator): re-read the tail as report fields and broken bonds.
    let mut wire = Wire { bytes: tail };
    let report = wire.pnm_report();
    if agrees(4) {
        expected_step = report.coupling_step;
    }
    class(validate::pnm_report(expected_step, &report));
    let mut header = wire.dem_report();
    if agrees(5) {
        header.coupling_step = expected_step;
    }
    let count = (wire.u32() % 8) as usize;
    let broken: Vec<BondBreak> = (0..count).map(|_| wire.bond()).collect();
    let (particles, bonds) = (wire.u64(), wire.u64());
    class(
        validate::dem_report(expected_step, &header, &broken, particles, bonds).map(|()| {
            for b in &broken {
                assert!(b.mode().is_some() && b.bond_id < bonds);
                assert!(b.particles.iter().all(|&p| p < particles));
            }
        }),
    );
    classes.join(",")
}

/// A VTK frame read back: an accepted frame passes the writer's own check and writes text
/// that reads back to the same frame (the reader refuses what the writer would not write).
pub fn vtk_frame(data: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(data) else {
        return "not utf-8".into();
    };
    match output::PolyData::from_xml(text) {
        Err(e) => match e {
            output::vtk::ReadError::Structure(_) => "structure".into(),
            output::vtk::ReadError::Value { .. } => "value".into(),
            output::vtk::ReadError::Inconsistent(_) => "inconsistent".into(),
        },
        Ok(frame) => {
            assert!(frame.check().is_ok(), "an accepted frame fails its check");
            let again = output::PolyData::from_xml(&frame.to_xml())
                .unwrap_or_else(|e| panic!("an accepted frame writes text it refuses: {e}"));
            // NaN != NaN: compare the texts, which print every value the same way.
            assert_eq!(
                again.to_xml(),
                frame.to_xml(),
                "the round trip changed the frame"
            );
            "ok".into()
        }
    }
}

/// A checkpoint state file: an accepted file is exactly the encoding of its header and payload
/// (nothing is read that the writer did not write), and its header passes its own check.
pub fn checkpoint_file(data: &[u8]) -> Outcome {
    use protocol::checkpoint::{decode, encode, CheckpointError};
    match decode(data) {
        Err(e) => match e {
            CheckpointError::NotACheckpoint => "not a checkpoint".into(),
            CheckpointError::FormatVersion { .. } => "format version".into(),
            CheckpointError::Truncated { .. } => "truncated".into(),
            CheckpointError::TrailingBytes { .. } => "trailing".into(),
            CheckpointError::Corrupted { .. } => "corrupted".into(),
            CheckpointError::BadVersionText => "version text".into(),
            other => format!("other: {other}"),
        },
        Ok((header, payload)) => {
            assert_eq!(
                encode(&header, &payload),
                data,
                "an accepted file re-encodes differently"
            );
            // The payload decoders of the processes: refusals, never a panic or an
            // allocation beyond what the payload's length bounds.
            let _ = protocol::checkpoint::decode_payload::<pnm::coupling::PnmSideState>(&payload);
            let _ = protocol::checkpoint::decode_payload::<(String, Vec<String>)>(&payload);
            let own = header.check(
                header.role,
                header.coupling_step,
                header.config_digest,
                header.packing_digest,
            );
            match own {
                Ok(()) => "ok".into(),
                // A well-formed file of another program or protocol version.
                Err(CheckpointError::OtherVersion { .. }) => "ok, other version".into(),
                Err(e) => panic!("a decoded header fails its own check: {e}"),
            }
        }
    }
}

/// Decodes a state file, changes one header field, the version text or a payload byte, and
/// encodes it again with a correct digest, so the edits reach the fields behind the digest.
fn edit_checkpoint(data: &[u8], rng: &mut SplitMix64) -> Option<Vec<u8>> {
    let (mut header, mut payload) = protocol::checkpoint::decode(data).ok()?;
    match rng.next_u64() % 7 {
        0 => header.role = rng.next_u64() as u32,
        6 => header.build_id = rng.next_u64(),
        1 => header.coupling_step = rng.next_u64(),
        2 => header.protocol_version = rng.next_u64() as u32,
        3 => header.program_version.push('x'),
        4 => payload.push(rng.next_u64() as u8),
        _ => {
            if !payload.is_empty() {
                let i = (rng.next_u64() % payload.len() as u64) as usize;
                payload[i] ^= 1 << (rng.next_u64() % 8);
            }
        }
    }
    Some(protocol::checkpoint::encode(&header, &payload))
}
