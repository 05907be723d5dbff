//! The drying stage's own view of a pore network: pores with void volume, height, region and the
//! ambient flag; throats with their two pores, entry radius, areas and length.
//!
//! It is deliberately independent of the network builder's types so the drying algorithm can be
//! built and tested on synthetic networks; an adapter (`from_network`) maps a built network onto
//! it. The pore's [`Region`] is the network's own type.

pub use crate::network::Region;
use run_config::MassExchangeArea;
use std::fmt;

/// One pore (a cell of the triangulation).
#[derive(Clone, Debug, PartialEq)]
pub struct DryingPore {
    /// Void volume, m3 (>= 0).
    pub volume: f64,
    /// The pore's power centre, m: its height z = `position[2]` sets the saturation-profile
    /// slices, all three coordinates the vapour solver's elimination order.
    pub position: [f64; 3],
    /// Main aggregate (initially full of liquid) or boundary layer (gas forever).
    pub region: Region,
    /// Boundary-layer cell touching the top wall: holds the ambient vapour pressure (Dirichlet).
    pub ambient: bool,
}

impl DryingPore {
    /// The liquid this pore holds at the start of a drying, m3: its void volume in the main
    /// aggregate, none in the boundary layer.
    pub fn initial_liquid(&self) -> f64 {
        if self.region == Region::Main {
            self.volume
        } else {
            0.0
        }
    }
}

/// One throat (a facet shared by two cells).
#[derive(Clone, Debug, PartialEq)]
pub struct DryingThroat {
    /// The two pores it joins (indices into [`DryingNetwork::pores`], distinct).
    pub pores: [u32; 2],
    /// Entry capillary radius r_ce, m (> 0): the larger, the earlier the gas passes.
    pub entry_radius: f64,
    /// Whole facet area |S|, m2 (default mass-exchange area).
    pub facet_area: f64,
    /// Void (fluid) area A_f of the facet, m2 (optional mass-exchange area).
    pub void_area: f64,
    /// Distance between the two power centres, m (>= 0; floored by the config before use).
    pub length: f64,
}

impl DryingThroat {
    /// The area that carries the vapour, m2: the facet area or the void area, as
    /// `[drying] mass_exchange_area` chooses.
    pub fn exchange_area(&self, choice: MassExchangeArea) -> f64 {
        match choice {
            MassExchangeArea::Facet => self.facet_area,
            MassExchangeArea::Void => self.void_area,
        }
    }
}

/// A pore network as the drying algorithm needs it: pores with void volume, position, region
/// and the ambient flag; throats with their two pores, entry radius, areas and length.
///
/// Independent of the network builder's types, so the drying algorithm can be built and tested
/// on synthetic networks; [`from_pore_network`](super::from_pore_network) maps a built network
/// onto it.
#[derive(Clone, Debug, PartialEq)]
pub struct DryingNetwork {
    /// Pores; a pore's id is its index (ties are broken by the lowest id).
    pub pores: Vec<DryingPore>,
    /// Throats.
    pub throats: Vec<DryingThroat>,
    /// Height H of the main aggregate, m (saturation-profile slices are k H / n above its bottom).
    pub height: f64,
}

/// Why a network cannot be dried: the first problem found, naming the pore or throat.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidNetwork {
    /// More pores than 32-bit pore ids can number.
    #[error("network: too many pores ({count})")]
    TooManyPores {
        /// Number of pores.
        count: usize,
    },
    /// No pore belongs to the main aggregate.
    #[error("network: no main pore to dry")]
    NoMainPore,
    /// The main pores' void volumes add up to zero.
    #[error("network: main pores hold no void volume to dry")]
    NoMainVolume,
    /// The aggregate height is not a positive number.
    #[error("network: aggregate height must be finite and > 0, got {height}")]
    Height {
        /// The height given, m.
        height: f64,
    },
    /// A pore's void volume is negative or not finite.
    #[error("pore {pore}: void volume must be finite and >= 0, got {volume}")]
    PoreVolume {
        /// Pore id.
        pore: usize,
        /// The volume given, m3.
        volume: f64,
    },
    /// A pore's power centre has a coordinate that is not finite.
    #[error("pore {pore}: position must be finite, got {position:?}")]
    PorePosition {
        /// Pore id.
        pore: usize,
        /// The position given, m.
        position: [f64; 3],
    },
    /// A main pore is flagged ambient.
    #[error("pore {pore}: only boundary-layer pores can be ambient")]
    AmbientMainPore {
        /// Pore id.
        pore: usize,
    },
    /// A connected part of the network has no ambient pore: its liquid could never evaporate
    /// and its gas would have no fixed vapour pressure.
    #[error("pore {pore}: its connected part of the network holds no ambient pore")]
    NoAmbientPore {
        /// The lowest pore id of that part.
        pore: usize,
    },
    /// A throat names a pore that does not exist.
    #[error("throat {throat}: pores {}, {}: only {pore_count} pores exist", pores[0], pores[1])]
    UnknownPore {
        /// Throat index.
        throat: usize,
        /// Its two pores.
        pores: [u32; 2],
        /// Number of pores in the network.
        pore_count: usize,
    },
    /// A throat joins a pore to itself.
    #[error("throat {throat}: joins pore {pore} to itself")]
    SelfThroat {
        /// Throat index.
        throat: usize,
        /// The pore.
        pore: u32,
    },
    /// A throat value is out of range.
    #[error("throat {throat}: {quantity} must be finite and {}, got {value}", quantity.range())]
    ThroatValue {
        /// Throat index.
        throat: usize,
        /// Which value.
        quantity: ThroatQuantity,
        /// The value given (SI).
        value: f64,
    },
    /// The throat area chosen as mass-exchange area is zero: no vapour could pass.
    #[error("throat {throat}: mass-exchange area ({area:?}) must be > 0, got {value}")]
    MassExchangeArea {
        /// Throat index.
        throat: usize,
        /// The area chosen by `[drying] mass_exchange_area`.
        area: MassExchangeArea,
        /// Its value, m2.
        value: f64,
    },
}

/// A checked value of a [`DryingThroat`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ThroatQuantity {
    /// [`DryingThroat::entry_radius`] (must be > 0).
    EntryRadius,
    /// [`DryingThroat::facet_area`] (must be >= 0).
    FacetArea,
    /// [`DryingThroat::void_area`] (must be >= 0).
    VoidArea,
    /// [`DryingThroat::length`] (must be >= 0).
    Length,
}

impl ThroatQuantity {
    /// The allowed range, as the error message states it.
    fn range(self) -> &'static str {
        match self {
            Self::EntryRadius => "> 0",
            _ => ">= 0",
        }
    }
}

impl fmt::Display for ThroatQuantity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::EntryRadius => "entry radius",
            Self::FacetArea => "facet area",
            Self::VoidArea => "void area",
            Self::Length => "length",
        })
    }
}

impl DryingNetwork {
    /// Checks every field and the connectivity the algorithm relies on: every connected part of
    /// the network must contain an ambient pore (otherwise its liquid could never evaporate and
    /// its gas would have no fixed vapour pressure).
    pub fn validate(&self) -> Result<(), InvalidNetwork> {
        self.validate_fields()?;
        self.validate_connectivity(&Adjacency::new(self))
    }

    /// The field checks of [`DryingNetwork::validate`] (ranges, throat ends), without the
    /// connectivity.
    pub(crate) fn validate_fields(&self) -> Result<(), InvalidNetwork> {
        let n = self.pores.len();
        if n >= u32::MAX as usize {
            return Err(InvalidNetwork::TooManyPores { count: n });
        }
        if !self.pores.iter().any(|p| p.region == Region::Main) {
            return Err(InvalidNetwork::NoMainPore);
        }
        if !(self.height.is_finite() && self.height > 0.0) {
            return Err(InvalidNetwork::Height {
                height: self.height,
            });
        }
        for (pore, p) in self.pores.iter().enumerate() {
            if !(p.volume.is_finite() && p.volume >= 0.0) {
                return Err(InvalidNetwork::PoreVolume {
                    pore,
                    volume: p.volume,
                });
            }
            if !p.position.iter().all(|c| c.is_finite()) {
                return Err(InvalidNetwork::PorePosition {
                    pore,
                    position: p.position,
                });
            }
            if p.ambient && p.region != Region::BoundaryLayer {
                return Err(InvalidNetwork::AmbientMainPore { pore });
            }
        }
        for (throat, th) in self.throats.iter().enumerate() {
            let [a, b] = th.pores;
            if a as usize >= n || b as usize >= n {
                return Err(InvalidNetwork::UnknownPore {
                    throat,
                    pores: th.pores,
                    pore_count: n,
                });
            }
            if a == b {
                return Err(InvalidNetwork::SelfThroat { throat, pore: a });
            }
            let bad = |quantity, value| InvalidNetwork::ThroatValue {
                throat,
                quantity,
                value,
            };
            if !(th.entry_radius.is_finite() && th.entry_radius > 0.0) {
                return Err(bad(ThroatQuantity::EntryRadius, th.entry_radius));
            }
            for (quantity, v) in [
                (ThroatQuantity::FacetArea, th.facet_area),
                (ThroatQuantity::VoidArea, th.void_area),
                (ThroatQuantity::Length, th.length),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(quantity, v));
                }
            }
        }
        Ok(())
    }

    /// The part of [`DryingNetwork::validate`] that depends only on which pores the throats
    /// join and which pores are ambient (a pure function of the topology): every connected
    /// part must reach an ambient pore. `adj` is the adjacency of this network; the field
    /// checks must have passed (throat ends in range).
    pub(crate) fn validate_connectivity(&self, adj: &Adjacency) -> Result<(), InvalidNetwork> {
        let n = self.pores.len();
        let mut seen = vec![false; n];
        let mut stack = Vec::new();
        for start in 0..n {
            if seen[start] {
                continue;
            }
            seen[start] = true;
            stack.push(start);
            let mut has_ambient = false;
            while let Some(p) = stack.pop() {
                has_ambient |= self.pores[p].ambient;
                for &(_, q) in adj.neighbours(p) {
                    let q = q as usize;
                    if !seen[q] {
                        seen[q] = true;
                        stack.push(q);
                    }
                }
            }
            if !has_ambient {
                return Err(InvalidNetwork::NoAmbientPore { pore: start });
            }
        }
        Ok(())
    }
}

/// Pore -> (throat, neighbour pore) lists in compressed form, in throat order per pore.
#[derive(Clone, Debug)]
pub(crate) struct Adjacency {
    start: Vec<usize>,
    entries: Vec<(u32, u32)>,
}

impl Adjacency {
    /// Builds the lists; throat pore indices must already be in range.
    pub(crate) fn new(net: &DryingNetwork) -> Self {
        let n = net.pores.len();
        let mut count = vec![0usize; n + 1];
        for th in &net.throats {
            count[th.pores[0] as usize + 1] += 1;
            count[th.pores[1] as usize + 1] += 1;
        }
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut entries = vec![(0u32, 0u32); count[n]];
        for (t, th) in net.throats.iter().enumerate() {
            let [a, b] = th.pores;
            entries[fill[a as usize]] = (t as u32, b);
            fill[a as usize] += 1;
            entries[fill[b as usize]] = (t as u32, a);
            fill[b as usize] += 1;
        }
        Self {
            start: count,
            entries,
        }
    }

    /// (throat, other pore) pairs of pore `p`.
    #[inline]
    pub(crate) fn neighbours(&self, p: usize) -> &[(u32, u32)] {
        &self.entries[self.start[p]..self.start[p + 1]]
    }
}
