//! The structure a [`PoreNetwork`] read from a file must have before anything indexes with it:
//! every id names an existing sphere, wall, pore or throat, every number is finite. A network
//! built by [`super::build`] has it by construction; a file may not (truncated, edited, from
//! another tool), and the dryer and the forces would otherwise index out of range.
//!
//! Physical ranges (a positive entry radius, a non-negative void volume, an ambient pore in
//! every connected part) are the dryer's to check (`pnm::drying::InvalidNetwork`).

use super::{PoreNetwork, VertexId};

/// The first structural fault of a network, naming the pore, throat or sphere.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Inconsistency {
    /// More main spheres announced than spheres stored.
    #[error("main_sphere_count = {main}, but the network stores {spheres} spheres")]
    MainSphereCount {
        /// The announced count.
        main: u32,
        /// Spheres stored.
        spheres: usize,
    },
    /// A vertex id is neither a stored sphere nor one of the six walls.
    #[error("{owner} {index}: vertex {vertex} is neither one of the {spheres} spheres nor a wall")]
    UnknownVertex {
        /// `pore` or `throat`.
        owner: &'static str,
        /// Its index.
        index: usize,
        /// Which of its vertices (0-based).
        vertex: usize,
        /// Spheres stored.
        spheres: usize,
    },
    /// A pore's throat slot names a throat that does not exist.
    #[error("pore {pore}: throat slot {slot} names throat {throat}, the network has {throats}")]
    UnknownThroat {
        /// Pore index.
        pore: usize,
        /// Slot 0-3.
        slot: usize,
        /// The throat index found.
        throat: usize,
        /// Throats stored.
        throats: usize,
    },
    /// A throat names a pore that does not exist, or the same pore twice.
    #[error("throat {throat}: pores {}, {} (the network has {pores} pores; two distinct ones needed)", ends[0], ends[1])]
    ThroatPores {
        /// Throat index.
        throat: usize,
        /// Its two pores.
        ends: [u32; 2],
        /// Pores stored.
        pores: usize,
    },
    /// A hidden-sphere id beyond the spheres.
    #[error("hidden sphere {id}: the network has {spheres} spheres")]
    HiddenSphere {
        /// The id found.
        id: u32,
        /// Spheres stored.
        spheres: usize,
    },
    /// A number that must be finite is NaN or infinite.
    #[error("{what} is not finite ({value})")]
    NotFinite {
        /// Which value, e.g. `throat 3 normal`.
        what: String,
        /// The value.
        value: f64,
    },
}

fn finite(what: impl FnOnce() -> String, values: &[f64]) -> Result<(), Inconsistency> {
    match values.iter().find(|v| !v.is_finite()) {
        None => Ok(()),
        Some(&value) => Err(Inconsistency::NotFinite {
            what: what(),
            value,
        }),
    }
}

fn vertex_ok(v: VertexId, spheres: usize) -> bool {
    match v.sphere_id() {
        Some(id) => (id as usize) < spheres,
        None => v.as_wall().is_some(),
    }
}

/// Checks the structure of `net` (see the module docs); the first fault found is returned.
pub fn check(net: &PoreNetwork) -> Result<(), Inconsistency> {
    let (spheres, pores, throats) = (net.spheres.len(), net.pores.len(), net.throats.len());
    if net.main_sphere_count as usize > spheres {
        return Err(Inconsistency::MainSphereCount {
            main: net.main_sphere_count,
            spheres,
        });
    }
    let mut scalars = vec![
        ("box_min", net.box_min.to_vec()),
        ("box_max", net.box_max.to_vec()),
    ];
    scalars.push((
        "aggregate bottom, height, boundary-layer thickness or minimum throat length",
        vec![
            net.aggregate_bottom,
            net.aggregate_height,
            net.boundary_layer_thickness,
            net.min_throat_length,
        ],
    ));
    for (what, values) in &scalars {
        finite(|| what.to_string(), values)?;
    }
    for (i, s) in net.spheres.iter().enumerate() {
        finite(
            || format!("sphere {i} centre or radius"),
            &[s.centre[0], s.centre[1], s.centre[2], s.radius],
        )?;
    }
    for (i, p) in net.pores.iter().enumerate() {
        if let Some(vertex) = p.vertices.iter().position(|&v| !vertex_ok(v, spheres)) {
            return Err(Inconsistency::UnknownVertex {
                owner: "pore",
                index: i,
                vertex,
                spheres,
            });
        }
        for (slot, t) in p.throats.iter().enumerate() {
            if let Some(t) = t.filter(|t| t.index() >= throats) {
                return Err(Inconsistency::UnknownThroat {
                    pore: i,
                    slot,
                    throat: t.index(),
                    throats,
                });
            }
        }
        finite(
            || format!("pore {i} position or volumes"),
            &[
                p.position[0],
                p.position[1],
                p.position[2],
                p.cell_volume,
                p.void_volume,
            ],
        )?;
    }
    for (i, t) in net.throats.iter().enumerate() {
        let [a, b] = t.pores;
        if a as usize >= pores || b as usize >= pores || a == b {
            return Err(Inconsistency::ThroatPores {
                throat: i,
                ends: t.pores,
                pores,
            });
        }
        if let Some(vertex) = t.spheres.iter().position(|&v| !vertex_ok(v, spheres)) {
            return Err(Inconsistency::UnknownVertex {
                owner: "throat",
                index: i,
                vertex,
                spheres,
            });
        }
        let values = [
            [t.entry_radius, t.facet_area, t.void_area, t.length].as_slice(),
            &t.normal,
            &t.cross_sections,
            &t.contact_lines,
        ]
        .concat();
        finite(|| format!("throat {i} geometry"), &values)?;
    }
    if let Some(&id) = net
        .hidden_spheres
        .iter()
        .find(|&&id| id as usize >= spheres)
    {
        return Err(Inconsistency::HiddenSphere { id, spheres });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::binary;
    use crate::network::fixtures::relaxed_random_packing;
    use crate::network::{ThroatId, Wall};
    use run_config::NetworkConfig;

    fn network() -> PoreNetwork {
        let packing = relaxed_random_packing(12, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, 5, 2000);
        PoreNetwork::build(&packing, &NetworkConfig::default(), None).unwrap()
    }

    /// A built network is consistent, and each broken id or number is refused by name. The
    /// first case was found by `fuzz` (target network_file): `PnmSide::new` sliced the
    /// spheres by a `main_sphere_count` read from the file and panicked.
    #[test]
    fn built_networks_pass_and_each_fault_is_named() {
        let net = network();
        check(&net).unwrap();
        let ns = net.spheres.len();
        type Corrupt<'a> = Box<dyn Fn(&mut PoreNetwork) + 'a>;
        let cases: Vec<(Corrupt, &str)> = vec![
            (
                Box::new(|n| n.main_sphere_count = n.spheres.len() as u32 + 1),
                "main_sphere_count",
            ),
            (
                Box::new(|n| n.pores[3].vertices[1] = VertexId::sphere(ns as u32)),
                "pore 3: vertex 1",
            ),
            (
                Box::new(|n| n.throats[2].spheres[0] = VertexId::sphere(u32::MAX - 7)),
                "throat 2: vertex 0",
            ),
            (
                Box::new(|n| n.pores[1].throats[0] = ThroatId::new(n.throats.len() as u32)),
                "pore 1: throat slot 0",
            ),
            (
                Box::new(|n| n.throats[4].pores = [0, 0]),
                "throat 4: pores 0, 0",
            ),
            (
                Box::new(|n| n.throats[4].pores[1] = n.pores.len() as u32),
                "throat 4",
            ),
            (
                Box::new(|n| n.hidden_spheres.push(ns as u32)),
                "hidden sphere",
            ),
            (
                Box::new(|n| n.throats[5].normal[2] = f64::NAN),
                "throat 5 geometry",
            ),
            (
                Box::new(|n| n.spheres[0].radius = f64::INFINITY),
                "sphere 0",
            ),
            (Box::new(|n| n.pores[0].void_volume = f64::NAN), "pore 0"),
            (Box::new(|n| n.box_max[1] = f64::NAN), "box_max"),
        ];
        for (corrupt, needle) in cases {
            let mut bad = net.clone();
            corrupt(&mut bad);
            let e = check(&bad).unwrap_err().to_string();
            assert!(e.contains(needle), "{needle:?} not in {e:?}");
            // The reader refuses the same file.
            let bytes = binary::to_bytes(&bad).unwrap();
            assert!(matches!(
                binary::from_bytes(&bytes),
                Err(binary::FormatError::Inconsistent(_))
            ));
        }
        let mut walls = net.clone();
        walls.pores[0].vertices[0] = VertexId::wall(Wall::TOP);
        assert!(check(&walls).is_ok(), "a wall is a valid vertex");
    }
}
