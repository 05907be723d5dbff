//! The PNM side of a coupled run, one coupling step at a time (PROTOCOL.md; model.md section 9):
//! a pore network, its dryer with the saturation profiles, and the capillary forces of the
//! current liquid distribution. No I/O and no messaging here: `pnm-proc serve` exchanges the
//! messages and writes the files, `pnm-proc dry` uses the same drain without a peer.
//!
//! Per coupling step `k` the caller runs, in this order:
//! 1. two-way, `k > 0`: [`PnmSide::set_positions`] with the DEM's positions of step `k - 1`
//!    (with [`PnmSide::follow_positions`] on, the network becomes the network of those
//!    centres and the liquid is carried over: model.md section 9, `network::update`,
//!    `drying::transfer`);
//! 2. `k > 0`: [`PnmSide::drain`] with `[coupling] saturation_interval`: one pore, or pores until
//!    the saturation fell by the interval;
//! 3. [`PnmSide::forces`]: the forces to send and their statistics;
//! 4. [`PnmSide::report`]: the step's report.
//!
//! Without [`PnmSide::follow_positions`] (one-way coupling) positions only are kept, for the
//! frames, with their largest displacement from the packing.
//!
//! ```
//! use pnm::coupling::PnmSide;
//! use pnm::forces::ForceOptions;
//! use pnm::network::PoreNetwork;
//! use protocol::packing::{Packing, Sphere};
//! use run_config::{DryingConfig, NetworkConfig};
//! // Eight touching spheres on a 2 x 2 x 2 lattice, with the boundary layer on top.
//! let spheres = (0..8)
//!     .map(|i| Sphere {
//!         centre: [(i % 2) as f64 * 1e-3, (i / 2 % 2) as f64 * 1e-3, (i / 4) as f64 * 1e-3],
//!         radius: 0.5e-3,
//!     })
//!     .collect();
//! let packing = Packing::new(spheres).unwrap();
//! let network = PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap();
//! let mut side = PnmSide::new(network, &DryingConfig::default(), ForceOptions::default()).unwrap();
//! let forces = side.forces().unwrap(); // coupling step 0: nothing drained yet
//! assert_eq!(side.report(0, &forces).drying_step, 0);
//! let drained = side.drain(0.0).unwrap(); // step 1: one pore
//! assert_eq!(drained.len(), 1);
//! assert!(side.dryer().saturation() < 1.0);
//! ```

use crate::drying::{
    from_pore_network, Dryer, DryerState, DryingError, ProfileRecorder, Slices, StepRecord,
};
use crate::forces::{capillary_forces, CapillaryForces, ForceError, ForceOptions, ForceStatistics};
use crate::network::update::UpdateError;
use crate::network::PoreNetwork;
use follow::Follow;
use followed::FollowedState;
use protocol::messages::PnmReport;
use run_config::DryingConfig;

mod follow;
mod followed;
pub use follow::{UpdateSeconds, UpdateTotals};

/// Why a coupling step failed.
#[derive(Debug, thiserror::Error)]
pub enum CouplingError {
    /// A drying step failed.
    #[error("drying step {step}")]
    Drying {
        /// The drying step (1 for the first emptied pore).
        step: usize,
        /// What failed.
        #[source]
        source: DryingError,
    },
    /// The forces could not be computed.
    #[error("capillary forces")]
    Forces(#[from] ForceError),
    /// The network could not follow the positions.
    #[error("network update")]
    Update(#[from] UpdateError),
    /// The liquid could not be carried over to the updated network.
    #[error("liquid state transfer to the updated network")]
    Transfer(#[source] DryingError),
    /// Draining again to a checkpoint's step did not reproduce its state (another network,
    /// config or build).
    #[error("drained again to drying step {steps}, the state differs from the checkpoint's")]
    ResumeDiverged {
        /// The checkpoint's drying step.
        steps: usize,
    },
    /// The two-way state of a checkpoint does not fit together (its digest held).
    #[error("the checkpoint's followed network state")]
    RestoredState(#[from] crate::network::update::RestoredStateError),
    /// The DEM's positions do not have three values per particle.
    #[error("{got} position values for {particles} particles (expected 3 per particle)")]
    PositionCount {
        /// Values received.
        got: usize,
        /// Main spheres of the network.
        particles: usize,
    },
}

/// The forces of one coupling step and their statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct StepForces {
    /// The forces on the spheres and walls.
    pub forces: CapillaryForces,
    /// Statistics of the main spheres' force magnitudes.
    pub statistics: ForceStatistics,
}

/// What [`PnmSide::resume_to`] continues from (checkpoints, docs/restart.md): the dryer's state
/// and the profiles recorded so far; in two-way coupling also the followed network, its
/// updater (triangulation, cell identities) and what the dryer of the last network update was
/// built from (`coupling::followed`). The initial network is not in it: it is built again
/// from the packing, which the checkpoint's digest pins.
///
/// Two states are equal when their encodings are, bit for bit.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct PnmSideState {
    dryer: DryerState,
    profiles: ProfileRecorder,
    followed: Option<FollowedState>,
}

impl PnmSideState {
    /// The state's bincode encoding (exact bits of every `f64`).
    pub fn encode(&self) -> Result<Vec<u8>, bincode::error::EncodeError> {
        bincode::serde::encode_to_vec(self, bincode::config::standard())
    }

    /// Drying steps done when the state was taken.
    pub fn drying_steps(&self) -> usize {
        self.dryer.steps()
    }
}

impl PartialEq for PnmSideState {
    fn eq(&self, other: &Self) -> bool {
        matches!((self.encode(), other.encode()), (Ok(a), Ok(b)) if a == b)
    }
}

impl std::fmt::Debug for PnmSideState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PnmSideState")
            .field("dryer", &self.dryer)
            .field("profiles", &self.profiles)
            .field("two_way", &self.followed.is_some())
            .finish_non_exhaustive()
    }
}

/// The PNM side of a coupled run (see the module documentation).
pub struct PnmSide {
    network: PoreNetwork,
    dryer: Dryer,
    drying: DryingConfig,
    slices: Slices,
    profiles: ProfileRecorder,
    options: ForceOptions,
    positions: Vec<[f64; 3]>,
    largest_displacement: f64,
    follow: Option<Follow>,
}

impl PnmSide {
    /// Adapts `network` for drying (every main pore full), records the initial profile, and
    /// starts from the packing's positions.
    pub fn new(
        network: PoreNetwork,
        drying: &DryingConfig,
        options: ForceOptions,
    ) -> Result<Self, DryingError> {
        let dryer = Dryer::new(from_pore_network(&network), drying)?;
        let slices = Slices::bottom_up(dryer.network(), drying.profile_slices);
        let mut profiles = ProfileRecorder::deciles();
        profiles.observe(dryer.saturation(), 0.0, &slices, &dryer.liquid_volumes());
        let main = network.main_sphere_count as usize;
        let positions = network.spheres[..main].iter().map(|s| s.centre).collect();
        Ok(Self {
            network,
            dryer,
            drying: drying.clone(),
            slices,
            profiles,
            options,
            positions,
            largest_displacement: 0.0,
            follow: None,
        })
    }

    /// The state to continue from; `None` in the approximate drying mode (its emptying-time
    /// schedule is not part of the state).
    pub fn checkpoint(&self) -> Option<PnmSideState> {
        Some(PnmSideState {
            dryer: self.dryer.checkpoint()?,
            profiles: self.profiles.clone(),
            followed: self.followed_state(),
        })
    }

    /// Whether [`PnmSide::checkpoint`] is supported with this drying configuration, known
    /// before the run starts: the exact drying mode, one-way or two-way.
    pub fn can_checkpoint(drying: &DryingConfig) -> bool {
        drying.mode == run_config::DryingMode::Exact
    }

    /// Brings a new side ([`PnmSide::new`] on the network the run started from, and in
    /// two-way coupling [`PnmSide::follow_positions`]) to `saved`: one-way, drained pore by
    /// pore from the start to the saved drying step (the drying is deterministic, and the
    /// grouping of steps into coupling steps does not change it); two-way, put back to the
    /// last network update (updater, network, the dryer rebuilt as the update built it) and
    /// drained from there. Then checked against `saved` bit for bit. Draining again rather
    /// than loading the vapour solver keeps its bordered factor exactly as in the
    /// uninterrupted run (docs/restart.md); it costs the drying alone, without forces,
    /// frames or exchange. Returns the drying steps drained again, in order.
    pub fn resume_to(&mut self, saved: &PnmSideState) -> Result<Vec<StepRecord>, CouplingError> {
        let target = saved.dryer.steps();
        match (&saved.followed, self.follow.is_some()) {
            (Some(f), true) => {
                if f.steps_at_last_update() > target {
                    return Err(CouplingError::ResumeDiverged { steps: target });
                }
                self.restore_followed(f)?;
            }
            (None, false) => {}
            // A two-way state for a one-way side, or the other way round.
            _ => return Err(CouplingError::ResumeDiverged { steps: target }),
        }
        let mut records = Vec::with_capacity(target.saturating_sub(self.dryer.steps()));
        while self.dryer.steps() < target {
            let done = self.drain(0.0)?;
            if done.is_empty() {
                break;
            }
            records.extend(done);
        }
        if self.checkpoint().as_ref() != Some(saved) {
            return Err(CouplingError::ResumeDiverged { steps: target });
        }
        Ok(records)
    }

    /// Takes the DEM's positions `[x0, y0, z0, x1, ...]` (m) of the main spheres.
    pub fn set_positions(&mut self, values: &[f64]) -> Result<(), CouplingError> {
        if values.len() != 3 * self.positions.len() {
            return Err(CouplingError::PositionCount {
                got: values.len(),
                particles: self.positions.len(),
            });
        }
        if self.follow.is_some() {
            return self.follow_to(values);
        }
        for ((p, x), sphere) in self
            .positions
            .iter_mut()
            .zip(values.chunks_exact(3))
            .zip(&self.network.spheres)
        {
            *p = [x[0], x[1], x[2]];
            let d = [0, 1, 2].map(|i| x[i] - sphere.centre[i]);
            let distance = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            self.largest_displacement = self.largest_displacement.max(distance);
        }
        Ok(())
    }

    /// Empties pores until the saturation fell by `saturation_interval` since the call began, at
    /// least one pore (none once dry), observing the profiles after every step. Returns the
    /// drying steps in order.
    pub fn drain(&mut self, saturation_interval: f64) -> Result<Vec<StepRecord>, CouplingError> {
        let start = self.dryer.saturation();
        let mut done = Vec::new();
        while let Some(step) = self.dryer.step() {
            let record = step.map_err(|source| CouplingError::Drying {
                step: self.dryer.steps() + 1,
                source,
            })?;
            // Only a step that reaches a profile's saturation reads the liquid (a copy in the
            // approximate mode).
            if self.profiles.is_due(record.saturation) {
                self.profiles.observe(
                    record.saturation,
                    record.time,
                    &self.slices,
                    &self.dryer.liquid_volumes(),
                );
            }
            self.check_balance();
            done.push(record);
            if start - record.saturation >= saturation_interval {
                break;
            }
        }
        Ok(done)
    }

    /// The capillary forces of the dryer's current pressures.
    pub fn forces(&self) -> Result<StepForces, CouplingError> {
        let forces =
            capillary_forces(&self.network, &self.dryer.liquid_pressures(), &self.options)?;
        let statistics = ForceStatistics::of(&forces.main);
        Ok(StepForces { forces, statistics })
    }

    /// The report of coupling step `coupling_step` with its `forces`; `finished` once dry.
    pub fn report(&self, coupling_step: u64, forces: &StepForces) -> PnmReport {
        let stats = &forces.statistics;
        PnmReport {
            coupling_step,
            drying_step: self.dryer.steps() as u64,
            time_s: self.dryer.time(),
            saturation: self.dryer.saturation(),
            evaporation_rate: self.dryer.evaporation_rate(),
            loaded_particles: stats.count,
            force_mean: stats.mean,
            force_sd: stats.sd,
            force_max: stats.max,
            force_min: stats.min,
            finished: u32::from(self.dryer.is_dry()),
            reserved: 0,
        }
    }

    /// The pore network.
    pub fn network(&self) -> &PoreNetwork {
        &self.network
    }

    /// The dryer (liquid volumes, pressures, clusters, time).
    pub fn dryer(&self) -> &Dryer {
        &self.dryer
    }

    /// The saturation profiles recorded so far.
    pub fn profiles(&self) -> &ProfileRecorder {
        &self.profiles
    }

    /// The bottom-up slices the profiles use.
    pub fn slices(&self) -> &Slices {
        &self.slices
    }

    /// The current particle positions (the packing's until [`PnmSide::set_positions`]).
    pub fn positions(&self) -> &[[f64; 3]] {
        &self.positions
    }

    /// The largest distance of any position handed in from the particle's packing centre
    /// (its centre in the initial network), m.
    pub fn largest_displacement(&self) -> f64 {
        self.largest_displacement
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::fixtures::relaxed_random_packing;
    use run_config::NetworkConfig;

    fn side() -> PnmSide {
        let packing = relaxed_random_packing(30, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, 23, 2000);
        let net = PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap();
        PnmSide::new(net, &DryingConfig::default(), ForceOptions::default()).unwrap()
    }

    /// Draining by intervals gives the same drying steps, profiles and final forces as draining
    /// one pore per call: the interval only groups steps.
    #[test]
    fn the_interval_only_groups_the_drying_steps() {
        let (mut single, mut grouped) = (side(), side());
        let mut one_by_one = Vec::new();
        while !single.dryer().is_dry() {
            let steps = single.drain(0.0).unwrap();
            assert_eq!(steps.len(), 1);
            one_by_one.extend(steps);
        }
        let mut batches = Vec::new();
        while !grouped.dryer().is_dry() {
            let before = grouped.dryer().saturation();
            let steps = grouped.drain(0.25).unwrap();
            let after = steps.last().unwrap().saturation;
            assert!(
                before - after >= 0.25 || after == 0.0,
                "{before} -> {after}"
            );
            batches.extend(steps);
        }
        assert_eq!(batches, one_by_one);
        assert_eq!(grouped.profiles().profiles, single.profiles().profiles);
        assert!(
            grouped.drain(0.0).unwrap().is_empty(),
            "nothing left to drain"
        );
        assert_eq!(grouped.forces().unwrap(), single.forces().unwrap());
        let report = grouped.report(7, &grouped.forces().unwrap());
        assert_eq!((report.coupling_step, report.finished), (7, 1));
        assert_eq!(report.drying_step as usize, one_by_one.len());
    }

    /// A side resumed from a checkpoint continues bit for bit like the side it was taken
    /// from: same drying steps, profiles, forces, reports, at every point of a whole run.
    #[test]
    fn a_resumed_side_continues_bit_for_bit() {
        let packing = relaxed_random_packing(30, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, 23, 2000);
        let build = || PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap();
        let cfg = DryingConfig::default();
        let mut original = side();
        let mut resumed_at = 0;
        let mut done_so_far = Vec::new();
        while !original.dryer().is_dry() {
            let saved = original
                .checkpoint()
                .expect("one-way exact mode checkpoints");
            let bytes = bincode::serde::encode_to_vec(&saved, bincode::config::standard()).unwrap();
            let (back, _): (PnmSideState, _) =
                bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
            assert_eq!(back, saved);
            let mut copy = PnmSide::new(build(), &cfg, ForceOptions::default()).unwrap();
            assert_eq!(copy.resume_to(&back).unwrap(), done_so_far);
            assert_eq!(copy.forces().unwrap(), original.forces().unwrap());
            // Both go on for a few steps (to the end for the last copies).
            for _ in 0..5 {
                let (a, b) = (original.drain(0.0).unwrap(), copy.drain(0.0).unwrap());
                assert_eq!(a, b, "after resuming at drying step {resumed_at}");
                done_so_far.extend(a);
                let (fa, fb) = (original.forces().unwrap(), copy.forces().unwrap());
                assert_eq!(fa, fb);
                assert_eq!(original.report(1, &fa), copy.report(1, &fb));
                assert_eq!(
                    original.dryer().liquid_volumes(),
                    copy.dryer().liquid_volumes()
                );
                assert_eq!(original.checkpoint(), copy.checkpoint());
            }
            assert_eq!(original.profiles().profiles, copy.profiles().profiles);
            resumed_at = original.dryer().steps();
        }
        assert!(resumed_at > 10, "the run had {resumed_at} steps");
        // The approximate mode is refused, not half saved.
        assert!(PnmSide::can_checkpoint(&cfg));
        let approximate = DryingConfig {
            mode: run_config::DryingMode::Approximate,
            ..cfg.clone()
        };
        assert!(!PnmSide::can_checkpoint(&approximate));
        // A state the drying does not reach again is refused.
        let mut fresh = side();
        fresh.drain(0.0).unwrap();
        let mut wrong = fresh.checkpoint().unwrap();
        wrong.profiles = ProfileRecorder::new(vec![0.5]);
        let mut other = PnmSide::new(build(), &cfg, ForceOptions::default()).unwrap();
        let err = other.resume_to(&wrong).err();
        assert!(matches!(
            err,
            Some(CouplingError::ResumeDiverged { steps: 1 })
        ));
    }

    #[test]
    fn positions_are_checked_and_their_displacement_tracked() {
        let mut s = side();
        let n = s.positions().len();
        let err = s.set_positions(&vec![0.0; 3 * n - 1]).unwrap_err();
        assert!(matches!(err, CouplingError::PositionCount { particles, .. } if particles == n));
        let mut moved: Vec<f64> = s.positions().iter().flatten().copied().collect();
        moved[3 * 4 + 2] += 2e-6;
        s.set_positions(&moved).unwrap();
        assert_eq!(s.positions()[4][2], moved[3 * 4 + 2]);
        assert!((s.largest_displacement() - 2e-6).abs() < 1e-18);
    }
}
