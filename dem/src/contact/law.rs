//! The pair law: one interaction between spheres i and j, seen from j.
//!
//! Sign conventions: the unit normal `n` points from the centre of i to the centre of j; the
//! overlap is R_i + R_j - |x_j - x_i| (positive when the spheres interpenetrate); the normal force
//! is positive in compression and pushes j along +n; the shear force is the tangential force on j.
//! The force on i is the opposite.

use nalgebra::Vector3;
use protocol::messages::BreakMode;
use run_config::ContactAfterBreak;

/// Normal stiffness k_n = 2 E R1 R2 / (R1 + R2) (N/m), thesis Eq. 6.4.
#[inline]
pub fn normal_stiffness(young_modulus: f64, r1: f64, r2: f64) -> f64 {
    2.0 * young_modulus * r1 * r2 / (r1 + r2)
}

/// Stiffness of a sphere against a rigid plane: the limit R2 -> infinity of
/// [`normal_stiffness`], 2 E R (N/m).
#[inline]
pub fn wall_stiffness(young_modulus: f64, r: f64) -> f64 {
    2.0 * young_modulus * r
}

/// Strength of one bond, from the smaller radius (thesis Eq. 6.7-6.8, model.md sec. 7).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BondStrength {
    /// F_n,max = sigma_t pi min(R1, R2)^2 (N).
    pub tensile: f64,
    /// Cohesive part of the shear strength, c pi min(R1, R2)^2 (N).
    pub cohesion: f64,
}

impl BondStrength {
    /// Strength of a bond between radii `r1` and `r2` for tensile strength `sigma_t` (Pa) and
    /// cohesion `c` (Pa).
    pub fn new(r1: f64, r2: f64, sigma_t: f64, c: f64) -> Self {
        let area = std::f64::consts::PI * r1.min(r2).powi(2);
        Self {
            tensile: sigma_t * area,
            cohesion: c * area,
        }
    }

    /// Shear strength F_s,max = c A + F_n tan(phi) at normal force `normal_force` (N,
    /// compression positive).
    #[inline]
    pub fn shear_limit(&self, normal_force: f64, friction_tan: f64) -> f64 {
        self.cohesion + normal_force * friction_tan
    }
}

/// Index of a bond in the order the bonds were made (0, 1, ...).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
pub struct BondId(pub u32);

impl BondId {
    /// The id as an index into a per-bond list.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// An intact bond.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Bond {
    /// Its id.
    pub id: BondId,
    /// Its strength.
    pub strength: BondStrength,
}

/// State an interaction carries from step to step.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairState {
    /// Shear force on j (N), kept in the current tangent plane.
    pub shear: Vector3<f64>,
    /// Overlap at which the normal force is zero (m): the overlap at bonding for pairs that were
    /// bonded (so bonds start force-free), zero for contacts that were never bonded. Once the
    /// bond is gone, [`PairState::follow_opening`] decides whether it follows an opening pair.
    pub reference_overlap: f64,
    /// The bond, while intact.
    pub bond: Option<Bond>,
}

impl PairState {
    /// A fresh contact without bond.
    pub fn contact() -> Self {
        Self {
            shear: Vector3::zeros(),
            reference_overlap: 0.0,
            bond: None,
        }
    }

    /// A force-free bond at the current overlap.
    pub fn bonded(bond: Bond, overlap: f64) -> Self {
        Self {
            shear: Vector3::zeros(),
            reference_overlap: overlap,
            bond: Some(bond),
        }
    }
}

/// Kinematics of one step.
#[derive(Clone, Copy, Debug)]
pub struct PairInput {
    /// Unit normal from i to j.
    pub normal: Vector3<f64>,
    /// Current overlap R_i + R_j - distance (m).
    pub overlap: f64,
    /// Relative tangential displacement of j with respect to i at the contact point during this
    /// step (m), perpendicular to `normal`.
    pub shear_increment: Vector3<f64>,
}

/// A bond failure as the pair law sees it (reported by [`PairState::update`]): how and under
/// which forces. Mode 1 ([`BreakMode::Tension`]): the tensile normal force reached F_n,max;
/// mode 2 ([`BreakMode::Shear`]): the shear force reached F_s,max = c A + F_n tan(phi).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Breakage {
    /// Failure mode.
    pub mode: BreakMode,
    /// Normal force at failure (N, compression positive).
    pub normal_force: f64,
    /// Shear force magnitude at failure (N).
    pub shear_force: f64,
}

/// Forces of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairResponse {
    /// Normal force (N, compression positive).
    pub normal_force: f64,
    /// Shear force on j (N).
    pub shear_force: Vector3<f64>,
    /// False when the pair neither touches nor is bonded (all forces zero).
    pub active: bool,
    /// Set when the bond failed during this step.
    pub broken: Option<Breakage>,
    /// Set when the bond's forces reached its strength but breaking was not allowed in this
    /// evaluation (`may_break = false` in [`PairState::resolve`]): the bond stays intact and
    /// carries these forces; the caller decides when it breaks.
    pub overloaded: Option<Breakage>,
}

const INACTIVE: PairResponse = PairResponse {
    normal_force: 0.0,
    shear_force: Vector3::new(0.0, 0.0, 0.0),
    active: false,
    broken: None,
    overloaded: None,
};

impl Bond {
    /// How the bond fails under normal force `normal_force` (N, compression positive) and
    /// shear force magnitude `shear_force` (N), if it does: mode 1 when -F_n >= F_n,max,
    /// otherwise mode 2 when |F_s| >= c A + F_n tan(phi).
    #[inline]
    pub fn failure(
        &self,
        normal_force: f64,
        shear_force: f64,
        friction_tan: f64,
    ) -> Option<Breakage> {
        let mode = if -normal_force >= self.strength.tensile {
            BreakMode::Tension
        } else if shear_force >= self.strength.shear_limit(normal_force, friction_tan) {
            BreakMode::Shear
        } else {
            return None;
        };
        Some(Breakage {
            mode,
            normal_force,
            shear_force,
        })
    }
}

impl PairState {
    /// The one rule for the zero-force overlap of a pair without bond (never bonded, or broken
    /// in tension or shear) at overlap `overlap`, where it carries no force: with
    /// [`ContactAfterBreak::Reformed`], a pair opened below its reference has the reference
    /// re-formed at max(overlap, 0), as JCFpm erases such an interaction and its collider makes
    /// a fresh one, zero-force at the overlap of that moment, when the spheres touch; with
    /// [`ContactAfterBreak::BondingOverlap`] nothing changes. Never-bonded pairs have reference
    /// 0, which the rule keeps.
    #[inline]
    pub fn follow_opening(&mut self, overlap: f64, rule: ContactAfterBreak) {
        if rule == ContactAfterBreak::Reformed
            && self.bond.is_none()
            && overlap < self.reference_overlap
        {
            self.reference_overlap = overlap.max(0.0);
        }
    }

    /// Advances the interaction by one step with normal stiffness `kn`, shear stiffness `ks`,
    /// friction coefficient `friction_tan` = tan(phi) and the reference rule `after_break`.
    ///
    /// Bonded: F_n = k_n (overlap - reference), tension allowed; mode 1 when -F_n >= F_n,max,
    /// mode 2 when |F_s| >= c A + F_n tan(phi). Unbonded: unilateral F_n = k_n max(0, overlap -
    /// reference), |F_s| <= F_n tan(phi). Shear is incremental (Eq. 6.5).
    #[inline]
    pub fn update(
        &mut self,
        input: &PairInput,
        kn: f64,
        ks: f64,
        friction_tan: f64,
        after_break: ContactAfterBreak,
    ) -> PairResponse {
        let stretch = input.overlap - self.reference_overlap;
        if self.bond.is_none() && stretch <= 0.0 {
            self.shear = Vector3::zeros();
            self.follow_opening(input.overlap, after_break);
            return INACTIVE;
        }
        self.advance_shear(input.normal, input.shear_increment, ks);
        let shear_norm = self.shear.norm();
        self.resolve(
            input.overlap,
            shear_norm,
            kn,
            friction_tan,
            true,
            after_break,
        )
    }

    /// The kinematic half of [`PairState::update`]: turns the old shear force into the tangent
    /// plane of `normal` keeping its magnitude, then adds `- ks increment`. It depends on the
    /// geometry and velocities only, so the contact loop runs it for all pairs in a pass of its
    /// own before [`PairState::resolve`].
    #[inline]
    pub fn advance_shear(&mut self, normal: Vector3<f64>, increment: Vector3<f64>, ks: f64) {
        self.rotate_shear(normal);
        self.shear -= increment * ks;
    }

    /// The first part of [`PairState::advance_shear`]: the old shear force turned into the
    /// tangent plane of `normal`, with its magnitude.
    #[inline]
    pub fn rotate_shear(&mut self, normal: Vector3<f64>) {
        let n = normal;
        let old = self.shear.norm();
        if old > 0.0 {
            let projected = self.shear - n * self.shear.dot(&n);
            let now = projected.norm();
            self.shear = if now > 0.0 {
                projected * (old / now)
            } else {
                Vector3::zeros()
            };
        }
    }

    /// The force half of [`PairState::update`], after [`PairState::advance_shear`];
    /// `shear_norm` is |shear| after it. A pair that neither touches nor is bonded drops its
    /// shear force and is inactive. A bond whose forces reach its strength ([`Bond::failure`])
    /// breaks when `may_break`; otherwise it stays intact and the response reports it as
    /// `overloaded` (the implicit solve breaks bonds only at equilibrium states). A pair left
    /// without bond and without force applies [`PairState::follow_opening`] with `after_break`.
    #[inline]
    pub fn resolve(
        &mut self,
        overlap: f64,
        shear_norm: f64,
        kn: f64,
        friction_tan: f64,
        may_break: bool,
        after_break: ContactAfterBreak,
    ) -> PairResponse {
        let stretch = overlap - self.reference_overlap;
        if self.bond.is_none() && stretch <= 0.0 {
            self.shear = Vector3::zeros();
            self.follow_opening(overlap, after_break);
            return INACTIVE;
        }
        let normal_force = kn * stretch;
        let mut broken = None;
        if let Some(bond) = self.bond {
            let failure = bond.failure(normal_force, shear_norm, friction_tan);
            match failure {
                Some(f) if may_break => {
                    self.bond = None;
                    broken = Some(f);
                }
                overloaded => {
                    return PairResponse {
                        normal_force,
                        shear_force: self.shear,
                        active: true,
                        broken: None,
                        overloaded,
                    };
                }
            }
        }
        // Frictional contact without cohesion (never bonded, or just broken).
        if stretch <= 0.0 {
            self.shear = Vector3::zeros();
            self.follow_opening(overlap, after_break);
            return PairResponse { broken, ..INACTIVE };
        }
        let limit = normal_force * friction_tan;
        let magnitude = shear_norm;
        if magnitude > limit {
            self.shear = if magnitude > 0.0 {
                self.shear * (limit / magnitude)
            } else {
                Vector3::zeros()
            };
        }
        PairResponse {
            normal_force,
            shear_force: self.shear,
            active: true,
            broken,
            overloaded: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const E: f64 = 30e9;
    const PSI: f64 = 0.2;
    const SIGMA_T: f64 = 4e6;
    const C: f64 = 40e6;
    const KEEP: ContactAfterBreak = ContactAfterBreak::BondingOverlap;

    fn tan30() -> f64 {
        30f64.to_radians().tan()
    }

    fn input(overlap: f64, shear_increment: [f64; 3]) -> PairInput {
        PairInput {
            normal: Vector3::z(),
            overlap,
            shear_increment: shear_increment.into(),
        }
    }

    #[test]
    fn stiffnesses_equal_the_formulas() {
        let (r1, r2) = (0.3e-3, 0.5e-3);
        let kn = normal_stiffness(E, r1, r2);
        let expected = 2.0 * E * r1 * r2 / (r1 + r2);
        assert_eq!(kn, expected);
        let ks = PSI * kn;
        // Measure them through the law: a small overlap and a small tangential slip.
        let mut state = PairState::contact();
        let delta = 1e-9;
        let slip = 1e-10;
        let out = state.update(&input(delta, [slip, 0.0, 0.0]), kn, ks, tan30(), KEEP);
        assert!(((out.normal_force / delta) - expected).abs() / expected < 1e-12);
        let measured_ks = -out.shear_force[0] / slip;
        assert!((measured_ks - PSI * expected).abs() / (PSI * expected) < 1e-12);
        // Equal spheres: k_n = E R; a sphere on a wall: 2 E R.
        assert!((normal_stiffness(E, r1, r1) - E * r1).abs() < 1e-6);
        assert_eq!(wall_stiffness(E, r1), 2.0 * E * r1);
    }

    #[test]
    fn bond_breaks_in_tension_at_fn_max() {
        let r = 0.18e-3;
        let kn = normal_stiffness(E, r, r);
        let strength = BondStrength::new(r, r, SIGMA_T, C);
        let fn_max = SIGMA_T * std::f64::consts::PI * r * r;
        assert!((strength.tensile - fn_max).abs() / fn_max < 1e-12);
        let overlap0 = 2e-9;
        let mut state = PairState::bonded(
            Bond {
                id: BondId(0),
                strength,
            },
            overlap0,
        );
        // At the bonding distance the bond carries no force.
        let out = state.update(&input(overlap0, [0.0; 3]), kn, PSI * kn, tan30(), KEEP);
        assert_eq!(out.normal_force, 0.0);
        let steps = 100_000;
        let max_stretch = 2.0 * fn_max / kn;
        let mut at_break = None;
        for s in 1..=steps {
            let stretch = max_stretch * s as f64 / steps as f64;
            let out = state.update(
                &input(overlap0 - stretch, [0.0; 3]),
                kn,
                PSI * kn,
                tan30(),
                KEEP,
            );
            if let Some(b) = out.broken {
                at_break = Some(b);
                assert!(
                    !out.active,
                    "a pair pulled apart carries no force after breaking"
                );
                break;
            }
            assert!(out.normal_force < 0.0);
        }
        let b = at_break.expect("bond must break");
        assert_eq!(b.mode, BreakMode::Tension);
        assert!((-b.normal_force - fn_max).abs() / fn_max < 1e-3, "{b:?}");
        assert!(state.bond.is_none());
    }

    #[test]
    fn bond_breaks_in_shear_at_fs_max_then_slides_at_tan_phi() {
        let (r1, r2) = (0.2e-3, 0.25e-3);
        let kn = normal_stiffness(E, r1, r2);
        let ks = PSI * kn;
        let strength = BondStrength::new(r1, r2, SIGMA_T, C);
        let area = std::f64::consts::PI * r1 * r1;
        let mut state = PairState::bonded(
            Bond {
                id: BondId(3),
                strength,
            },
            0.0,
        );
        // Compressive preload F_n = 0.3 N raises the shear strength by F_n tan(phi).
        let preload = 0.3;
        let overlap = preload / kn;
        let fs_max = C * area + preload * tan30();
        let steps = 100_000;
        let slip_total = 2.0 * fs_max / ks;
        let dslip = slip_total / steps as f64;
        let mut at_break = None;
        let mut s = 0;
        while s < steps {
            s += 1;
            let out = state.update(&input(overlap, [dslip, 0.0, 0.0]), kn, ks, tan30(), KEEP);
            if let Some(b) = out.broken {
                at_break = Some(b);
                break;
            }
        }
        let b = at_break.expect("bond must break in shear");
        assert_eq!(b.mode, BreakMode::Shear);
        assert!(
            (b.shear_force - fs_max).abs() / fs_max < 1e-3,
            "{b:?} vs {fs_max}"
        );
        assert!((b.normal_force - preload).abs() / preload < 1e-12);
        // Keep sliding: the broken bond is a frictional contact with |F_s| / F_n = tan(phi).
        for _ in 0..1000 {
            let out = state.update(&input(overlap, [dslip, 0.0, 0.0]), kn, ks, tan30(), KEEP);
            assert!(out.active && out.broken.is_none());
            let ratio = out.shear_force.norm() / out.normal_force;
            assert!((ratio - tan30()).abs() / tan30() < 1e-9, "{ratio}");
        }
        // Without compression there is no cohesion left: separating removes every force.
        let out = state.update(&input(-1e-9, [dslip, 0.0, 0.0]), kn, ks, tan30(), KEEP);
        assert!(!out.active);
        assert_eq!(out.shear_force, Vector3::zeros());
    }

    #[test]
    fn shear_force_follows_a_rotating_tangent_plane() {
        let kn = 1e6;
        let mut state = PairState::contact();
        let _ = state.update(&input(1e-6, [1e-7, 0.0, 0.0]), kn, 0.2 * kn, 1.0, KEEP);
        let before = state.shear.norm();
        // Rotate the normal by 10 degrees about y: the shear stays tangent with its magnitude.
        let a = 10f64.to_radians();
        let rotated = PairInput {
            normal: Vector3::new(a.sin(), 0.0, a.cos()),
            overlap: 1e-6,
            shear_increment: Vector3::zeros(),
        };
        let out = state.update(&rotated, kn, 0.2 * kn, 1.0, KEEP);
        assert!(out.shear_force.dot(&rotated.normal).abs() < 1e-12 * before);
        assert!((out.shear_force.norm() - before).abs() < 1e-12 * before);
    }

    const REFORMED: ContactAfterBreak = ContactAfterBreak::Reformed;

    /// Normal force of `state` at overlap `overlap`, no slip (0 when inactive).
    fn force_at(
        state: &mut PairState,
        overlap: f64,
        kn: f64,
        rule: ContactAfterBreak,
    ) -> PairResponse {
        state.update(&input(overlap, [0.0; 3]), kn, PSI * kn, tan30(), rule)
    }

    /// Two bonded spheres pulled apart past F_n,max and pushed back: with the bonding overlap
    /// kept, the broken pair pushes back only from the bonding overlap on; re-formed (JCFpm),
    /// from the smallest overlap it reached after the break (here the overlap of the break
    /// minus a further opening), with the stiffness k_n.
    #[test]
    fn a_contact_broken_in_tension_pushes_back_from_the_overlap_it_opened_to() {
        let r = 0.18e-3;
        let kn = normal_stiffness(E, r, r);
        let strength = BondStrength::new(r, r, SIGMA_T, C);
        let at_break = strength.tensile / kn;
        let overlap0 = 4.0 * at_break;
        let run = |rule: ContactAfterBreak| {
            let mut state = PairState::bonded(
                Bond {
                    id: BondId(0),
                    strength,
                },
                overlap0,
            );
            let steps = 1000;
            let mut broke_at = None;
            for s in 1..=steps {
                let overlap = overlap0 - 2.0 * at_break * s as f64 / steps as f64;
                if force_at(&mut state, overlap, kn, rule).broken.is_some() {
                    broke_at = Some(overlap);
                    break;
                }
            }
            let broke_at = broke_at.expect("the bond breaks in tension");
            assert!((overlap0 - broke_at - at_break).abs() < 2e-3 * at_break);
            // Opens a little further, then closes again past the bonding overlap.
            let opened = broke_at - 0.5 * at_break;
            assert!(!force_at(&mut state, opened, kn, rule).active);
            let closing: Vec<f64> = (1..=10)
                .map(|k| {
                    let overlap = opened + (overlap0 + at_break - opened) * k as f64 / 10.0;
                    force_at(&mut state, overlap, kn, rule).normal_force
                })
                .collect();
            (opened, closing)
        };
        let (opened, reformed) = run(REFORMED);
        let (_, kept) = run(KEEP);
        for (k, (fr, fk)) in reformed.iter().zip(&kept).enumerate() {
            let overlap = opened + (overlap0 + at_break - opened) * (k + 1) as f64 / 10.0;
            let want = kn * (overlap - opened);
            assert!((fr - want).abs() <= 1e-9 * want, "{k}: {fr} vs {want}");
            let want_kept = kn * (overlap - overlap0).max(0.0);
            assert!((fk - want_kept).abs() <= 1e-9 * kn * at_break, "{k}: {fk}");
        }
        // Where the rules differ, the re-formed contact pushes and the kept one does not.
        assert!(reformed[0] > 0.0 && kept[0] == 0.0);
    }

    /// A bond broken in shear under compression keeps its contact and its reference while it
    /// stays closed (both rules, as JCFpm keeps the interaction); once it opens the rules part:
    /// re-formed follows the opening, down to touching (never tensile, never negative).
    #[test]
    fn a_shear_broken_contact_that_opens_and_closes_again() {
        let (r1, r2) = (0.2e-3, 0.25e-3);
        let kn = normal_stiffness(E, r1, r2);
        let ks = PSI * kn;
        let strength = BondStrength::new(r1, r2, SIGMA_T, C);
        let overlap0 = 1e-8;
        let preload = 0.3;
        let loaded = overlap0 + preload / kn;
        let run = |rule: ContactAfterBreak| {
            let mut state = PairState::bonded(
                Bond {
                    id: BondId(1),
                    strength,
                },
                overlap0,
            );
            let fs_max = strength.shear_limit(preload, tan30());
            let dslip = 2.0 * fs_max / ks / 10_000.0;
            let mut broke = false;
            for _ in 0..10_000 {
                let out = state.update(&input(loaded, [dslip, 0.0, 0.0]), kn, ks, tan30(), rule);
                if let Some(b) = out.broken {
                    assert_eq!(b.mode, BreakMode::Shear);
                    broke = true;
                    break;
                }
            }
            assert!(broke);
            // Still closed: the reference is the bonding overlap under both rules.
            let closed = force_at(&mut state, loaded, kn, rule);
            assert!((closed.normal_force - preload).abs() < 1e-9 * preload);
            assert_eq!(state.reference_overlap, overlap0);
            // Opens to half the bonding overlap, closes to 1.5 of it.
            let half = force_at(&mut state, 0.5 * overlap0, kn, rule);
            assert!(!half.active);
            let reclosed = force_at(&mut state, 1.5 * overlap0, kn, rule).normal_force;
            // Opens past touching, then closes to 0.25 of the bonding overlap.
            assert!(!force_at(&mut state, -overlap0, kn, rule).active);
            let after_gap = force_at(&mut state, 0.25 * overlap0, kn, rule).normal_force;
            (reclosed, after_gap, state.reference_overlap)
        };
        let (reclosed, after_gap, reference) = run(REFORMED);
        assert!((reclosed - kn * overlap0).abs() < 1e-9 * kn * overlap0);
        assert!((after_gap - 0.25 * kn * overlap0).abs() < 1e-9 * kn * overlap0);
        assert_eq!(reference, 0.0);
        let (reclosed, after_gap, reference) = run(KEEP);
        assert!((reclosed - 0.5 * kn * overlap0).abs() < 1e-9 * kn * overlap0);
        assert_eq!(after_gap, 0.0);
        assert_eq!(reference, overlap0);
    }

    /// A contact that was never bonded has reference 0 and keeps it: both rules give the same
    /// bits over an opening and closing sequence with slip.
    #[test]
    fn a_never_bonded_contact_is_the_same_under_both_rules() {
        let kn = 1e6;
        let mut a = PairState::contact();
        let mut b = PairState::contact();
        for k in 0..200 {
            let overlap = 1e-6 * ((k as f64) * 0.37).sin();
            let slip = [1e-8 * ((k as f64) * 0.11).cos(), 2e-9, 0.0];
            let ra = a.update(&input(overlap, slip), kn, 0.2 * kn, tan30(), KEEP);
            let rb = b.update(&input(overlap, slip), kn, 0.2 * kn, tan30(), REFORMED);
            assert_eq!(ra, rb, "step {k}");
            assert_eq!(a, b, "step {k}");
            assert_eq!(a.reference_overlap, 0.0);
        }
    }
}
