//! Comparing two networks of the same spheres cell by cell, whatever their pore and throat
//! numbering: the check that an updated network ([`super::update`]) is the network built from
//! scratch (model.md section 9: same cells as vertex sets, same volumes, areas, entry radii and
//! lengths).
//!
//! A pore is named by its sorted vertex set, a throat by the vertex sets of its two pores.
//! Each value is compared relative to its natural scale: volumes to the pore's cell volume,
//! areas to the facet area, the entry radius to itself, positions to the box diagonal,
//! cross-sections and contact lines per sphere. A length is the distance of two power centres
//! whose rounding is relative to their position in the box, so it is compared relative to the
//! larger of itself and the mean main-sphere radius: below that the cancellation, not the
//! network, sets the digits.

use super::{Pore, PoreNetwork, Throat, VertexId};
use std::collections::HashMap;

/// The largest relative difference found, and where.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    /// Largest relative difference of any compared value.
    pub relative: f64,
    /// Which value (for the message of a failing test).
    pub at: String,
}

/// Why two networks are not the same cells.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the networks differ in their cells: {0}")]
pub struct TopologyDifference(pub String);

type PoreKey = [u32; 4];

fn key_of(v: &[VertexId; 4]) -> PoreKey {
    // Spheres sort before walls (walls are the largest encodings).
    let mut k = v.map(encode);
    k.sort_unstable();
    k
}

fn encode(v: VertexId) -> u32 {
    v.sphere_id()
        .unwrap_or_else(|| VertexId::FIRST_WALL + v.as_wall().map_or(0, |w| w.index() as u32))
}

fn rel(a: f64, b: f64, scale: f64) -> f64 {
    if a == b {
        return 0.0;
    }
    (a - b).abs() / scale.abs().max(f64::MIN_POSITIVE)
}

struct Worst(Difference);

impl Worst {
    fn see(&mut self, d: f64, at: impl FnOnce() -> String) {
        if d > self.0.relative {
            self.0 = Difference {
                relative: d,
                at: at(),
            };
        }
    }
}

/// Compares `a` with `b` (see the module docs): `Err` if their cells, throats, regions or
/// hidden spheres differ, else the largest relative difference of the values.
pub fn compare(a: &PoreNetwork, b: &PoreNetwork) -> Result<Difference, TopologyDifference> {
    let differ = |what: String| Err(TopologyDifference(what));
    if a.pores.len() != b.pores.len() {
        return differ(format!("{} vs {} pores", a.pores.len(), b.pores.len()));
    }
    if a.throats.len() != b.throats.len() {
        return differ(format!(
            "{} vs {} throats",
            a.throats.len(),
            b.throats.len()
        ));
    }
    if a.hidden_spheres != b.hidden_spheres {
        return differ(format!(
            "hidden spheres {:?} vs {:?}",
            a.hidden_spheres, b.hidden_spheres
        ));
    }
    let index_b: HashMap<PoreKey, usize> = b
        .pores
        .iter()
        .enumerate()
        .map(|(i, p)| (key_of(&p.vertices), i))
        .collect();
    let diagonal = (0..3)
        .map(|k| (a.box_max[k] - a.box_min[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    let main = &a.spheres[..a.main_sphere_count as usize];
    let mean_radius = main.iter().map(|s| s.radius).sum::<f64>() / main.len().max(1) as f64;
    let mut worst = Worst(Difference {
        relative: 0.0,
        at: "nothing".into(),
    });
    for (i, p) in a.pores.iter().enumerate() {
        let k = key_of(&p.vertices);
        let Some(&j) = index_b.get(&k) else {
            return differ(format!(
                "pore {i} of the first ({k:?}) is no pore of the second"
            ));
        };
        let q = &b.pores[j];
        if (p.walls, p.region, p.ambient) != (q.walls, q.region, q.ambient) {
            return differ(format!("pore {k:?}: walls, region or ambient flag"));
        }
        compare_pore(p, q, diagonal, &k, &mut worst);
    }
    let throat_key = |net: &PoreNetwork, t: &Throat| {
        let mut k = t.pores.map(|p| key_of(&net.pores[p as usize].vertices));
        k.sort_unstable();
        k
    };
    let index_tb: HashMap<[PoreKey; 2], usize> = b
        .throats
        .iter()
        .enumerate()
        .map(|(i, t)| (throat_key(b, t), i))
        .collect();
    for t in &a.throats {
        let k = throat_key(a, t);
        let Some(&j) = index_tb.get(&k) else {
            return differ(format!("the throat between {:?} and {:?}", k[0], k[1]));
        };
        let u = &b.throats[j];
        if t.walls != u.walls {
            return differ(format!("throat {k:?}: walls"));
        }
        // Orient both from the pore with the smaller vertex set.
        let flip = |net: &PoreNetwork, th: &Throat| {
            key_of(&net.pores[th.pores[0] as usize].vertices) != k[0]
        };
        let (sa, sb) = (
            if flip(a, t) { -1.0 } else { 1.0 },
            if flip(b, u) { -1.0 } else { 1.0 },
        );
        let at = || format!("throat {k:?}");
        worst.see(rel(t.entry_radius, u.entry_radius, t.entry_radius), || {
            format!("{} entry radius", at())
        });
        worst.see(rel(t.facet_area, u.facet_area, t.facet_area), || {
            format!("{} facet area", at())
        });
        worst.see(rel(t.void_area, u.void_area, t.facet_area), || {
            format!("{} void area", at())
        });
        worst.see(rel(t.length, u.length, t.length.max(mean_radius)), || {
            format!("{} length", at())
        });
        for c in 0..3 {
            worst.see(rel(sa * t.normal[c], sb * u.normal[c], 1.0), || {
                format!("{} normal", at())
            });
        }
        // Per sphere of the facet.
        let per_sphere = |th: &Throat| {
            let mut v: Vec<(u32, f64, f64)> = (0..3)
                .map(|m| {
                    (
                        encode(th.spheres[m]),
                        th.cross_sections[m],
                        th.contact_lines[m],
                    )
                })
                .collect();
            v.sort_by_key(|x| x.0);
            v
        };
        let (pa, pb) = (per_sphere(t), per_sphere(u));
        for (x, y) in pa.iter().zip(&pb) {
            if x.0 != y.0 {
                return differ(format!("{}: facet spheres", at()));
            }
            worst.see(rel(x.1, y.1, t.facet_area), || {
                format!("{} cross-section", at())
            });
            let line_scale = pa.iter().map(|s| s.2).fold(0.0, f64::max);
            worst.see(rel(x.2, y.2, line_scale), || {
                format!("{} contact line", at())
            });
        }
    }
    Ok(worst.0)
}

fn compare_pore(p: &Pore, q: &Pore, diagonal: f64, k: &PoreKey, worst: &mut Worst) {
    let at = |what: &str| format!("pore {k:?} {what}");
    worst.see(rel(p.cell_volume, q.cell_volume, p.cell_volume), || {
        at("cell volume")
    });
    worst.see(rel(p.void_volume, q.void_volume, p.cell_volume), || {
        at("void volume")
    });
    for c in 0..3 {
        worst.see(rel(p.position[c], q.position[c], diagonal), || {
            at("power centre")
        });
    }
}
