//! The drying stage's own view of a pore network: pores with void volume, height, region and the
//! ambient flag; throats with their two pores, entry radius, areas and length.
//!
//! It is deliberately independent of the network builder's types so the drying algorithm can be
//! built and tested on synthetic networks; an adapter maps a built network onto it.

/// Which part of the domain a pore belongs to (model.md section 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Region {
    /// A pore of the main aggregate: initially full of liquid.
    Main,
    /// A pore of the boundary layer above the aggregate: gas forever.
    BoundaryLayer,
}

/// One pore (a cell of the triangulation).
#[derive(Clone, Debug, PartialEq)]
pub struct DryingPore {
    /// Void volume, m3 (>= 0).
    pub volume: f64,
    /// The pore's power centre, m: its height z = `position[2]` sets the saturation-profile
    /// slices, all three coordinates the vapour solver's elimination order.
    pub position: [f64; 3],
    /// Main aggregate or boundary layer.
    pub region: Region,
    /// Boundary-layer cell touching the top wall: holds the ambient vapour pressure (Dirichlet).
    pub ambient: bool,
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

/// A pore network as the drying algorithm needs it.
#[derive(Clone, Debug, PartialEq)]
pub struct DryingNetwork {
    /// Pores; a pore's id is its index (ties are broken by the lowest id).
    pub pores: Vec<DryingPore>,
    /// Throats.
    pub throats: Vec<DryingThroat>,
    /// Height H of the main aggregate, m (saturation-profile slices are k H / n above its bottom).
    pub height: f64,
}

/// Why a network cannot be dried.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NetworkError {
    /// A pore field is out of range.
    #[error("pore {pore}: {reason}")]
    Pore {
        /// Pore id.
        pore: usize,
        /// What is wrong.
        reason: String,
    },
    /// A throat field is out of range.
    #[error("throat {throat}: {reason}")]
    Throat {
        /// Throat index.
        throat: usize,
        /// What is wrong.
        reason: String,
    },
    /// The network as a whole is unusable.
    #[error("network: {0}")]
    Network(String),
}

impl DryingNetwork {
    /// Checks every field and the connectivity the algorithm relies on: every connected part of
    /// the network must contain an ambient pore (otherwise its liquid could never evaporate and
    /// its gas would have no fixed vapour pressure).
    pub fn validate(&self) -> Result<(), NetworkError> {
        let n = self.pores.len();
        if n >= u32::MAX as usize {
            return Err(NetworkError::Network(format!("too many pores ({n})")));
        }
        if !self.pores.iter().any(|p| p.region == Region::Main) {
            return Err(NetworkError::Network("no main pore to dry".into()));
        }
        if !(self.height.is_finite() && self.height > 0.0) {
            return Err(NetworkError::Network(format!(
                "aggregate height must be finite and > 0, got {}",
                self.height
            )));
        }
        for (i, p) in self.pores.iter().enumerate() {
            if !(p.volume.is_finite() && p.volume >= 0.0) {
                return Err(NetworkError::Pore {
                    pore: i,
                    reason: format!("void volume must be finite and >= 0, got {}", p.volume),
                });
            }
            if !p.position.iter().all(|c| c.is_finite()) {
                return Err(NetworkError::Pore {
                    pore: i,
                    reason: format!("position must be finite, got {:?}", p.position),
                });
            }
            if p.ambient && p.region != Region::BoundaryLayer {
                return Err(NetworkError::Pore {
                    pore: i,
                    reason: "only boundary-layer pores can be ambient".into(),
                });
            }
        }
        for (t, th) in self.throats.iter().enumerate() {
            let [a, b] = th.pores;
            let bad = |reason: String| NetworkError::Throat { throat: t, reason };
            if a as usize >= n || b as usize >= n {
                return Err(bad(format!("pores {a}, {b}: only {n} pores exist")));
            }
            if a == b {
                return Err(bad(format!("joins pore {a} to itself")));
            }
            if !(th.entry_radius.is_finite() && th.entry_radius > 0.0) {
                return Err(bad(format!(
                    "entry radius must be finite and > 0, got {}",
                    th.entry_radius
                )));
            }
            for (name, v) in [
                ("facet area", th.facet_area),
                ("void area", th.void_area),
                ("length", th.length),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(format!("{name} must be finite and >= 0, got {v}")));
                }
            }
        }
        // Every connected part must reach an ambient pore.
        let adj = Adjacency::new(self);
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
                return Err(NetworkError::Pore {
                    pore: start,
                    reason: "its connected part of the network holds no ambient pore".into(),
                });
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
