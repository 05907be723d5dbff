"""The pair law of model.md section 7 (dem-proc's dem/src/contact/law.rs) for many pairs at once.

One step of k interactions between spheres i and j, seen from j: the unit normal n points from
the centre of i to the centre of j, the overlap is R_i + R_j - |x_j - x_i|, the normal force is
positive in compression and pushes j along +n, the shear force is the tangential force on j.

- Bonded (intact): F_n = k_n (overlap - overlap at bonding), tension allowed; mode 1 (tension)
  when -F_n >= F_n,max, else mode 2 (shear) when |F_s| >= c A + F_n tan(phi).
- Not bonded (never bonded: reference 0; broken: the overlap at bonding): unilateral, F_n =
  k_n max(0, overlap - reference), |F_s| <= F_n tan(phi); a pair that does not touch drops its
  shear force. With `[dem] contact_after_break = "reformed"` (JCFpm's contact re-formed at the
  overlap of the moment), a pair without bond and without force whose overlap is below its
  reference has the reference re-formed at max(overlap, 0) (dem-proc's
  `PairState::follow_opening`).
- Shear is incremental: the old shear force is turned into the new tangent plane keeping its
  magnitude, then - k_s times the relative tangential displacement of the contact points in
  this step (velocities times dt) is added.

No I/O, no state: the caller keeps the shear forces, the intact flags and the references. Dot products and
norms are written out component by component, so every pair's result is the same bits whatever
the number of pairs in the call (the LAMMPS adapter relies on this for rank-independent results).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a . b of (k, 3) arrays, summed x, y, z in that order."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b of (k, 3) arrays."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


@dataclass
class PairStep:
    """What one step of the law gives for k pairs."""

    normal: np.ndarray  # (k, 3) unit normal from i to j (zero for pairs that do not act)
    normal_force: np.ndarray  # (k,) F_n (N, compression positive; 0 where not active)
    force: np.ndarray  # (k, 3) force on j (N); the force on i is its opposite
    torque_arm: np.ndarray  # (k, 3) n x F_s: the torque on i is -R_i times it, on j -R_j times it
    active: np.ndarray  # (k,) bool: the pair carries force
    tension: np.ndarray  # (k,) bool: the bond broke in tension in this step
    shear_break: np.ndarray  # (k,) bool: the bond broke in shear in this step
    overlap: np.ndarray  # (k,) R_i + R_j - distance (m)


def pair_step(
    xi, xj, vi, vj, wi, wj, ri, rj, kn, ks, reference, shear, intact, tensile, cohesion,
    friction_tan: float, dt: float, reformed: bool = False,
) -> PairStep:
    """Advances k interactions by one step of length dt.

    Positions x, velocities v, angular velocities w (k, 3) of both spheres, radii r (k,),
    stiffnesses k_n, k_s (k,), reference overlaps (k,), strengths F_n,max and c A (k,; read
    where intact). `shear` (k, 3) and `intact` (k,) bool are updated in place: bonds that fail
    are no longer intact, and their pair goes on as a frictional contact in the same step.
    With `reformed`, `reference` (k,) is updated in place too (the module's rule)."""
    k = len(ri)
    d = xj - xi
    dist2 = dot(d, d)
    reach = ri + rj - reference
    # Unbonded pairs beyond their reach neither touch nor keep a shear force.
    near = intact | (dist2 < reach * reach)
    shear[~near] = 0.0
    dist = np.sqrt(dist2, where=near, out=np.ones(k))
    nrm = d * (1.0 / dist)[:, None]
    nrm[~near] = 0.0
    # The old shear force turned into the new tangent plane, with its magnitude.
    old = np.sqrt(dot(shear, shear))
    proj = shear - nrm * dot(shear, nrm)[:, None]
    now = np.sqrt(dot(proj, proj))
    turn = old > 0.0
    keep = turn & (now > 0.0)
    shear[keep] = proj[keep] * (old[keep] / now[keep])[:, None]
    shear[turn & ~keep] = 0.0
    # Increment: the velocity of each surface at the contact point, tangential part, times dt.
    ci = vi + cross(wi, nrm * ri[:, None])
    cj = vj - cross(wj, nrm * rj[:, None])
    vrel = cj - ci
    vt = vrel - nrm * dot(vrel, nrm)[:, None]
    shear[near] -= (vt[near] * dt) * ks[near][:, None]
    shear_norm = np.sqrt(dot(shear, shear))
    overlap = (ri + rj) - dist
    stretch = overlap - reference
    fn = kn * stretch
    was_intact = intact.copy()
    tension = was_intact & near & (-fn >= tensile)
    shear_break = was_intact & near & ~tension & (shear_norm >= cohesion + fn * friction_tan)
    intact &= ~(tension | shear_break)
    # Frictional contacts without cohesion (never bonded, broken before or in this step).
    loose = near & ~intact
    apart = loose & (stretch <= 0.0)
    shear[apart] = 0.0
    sliding = loose & ~apart
    limit = fn * friction_tan
    over = sliding & (shear_norm > limit)
    scale = np.divide(limit, shear_norm, out=np.zeros(k), where=over & (shear_norm > 0.0))
    shear[over] *= scale[over][:, None]
    active = intact | sliding
    if reformed:
        # Pairs without bond and without force: out of reach, or apart (stretch <= 0).
        gone = ~intact & ~sliding
        opened = (ri + rj) - np.sqrt(dist2)
        follow = gone & (opened < reference)
        reference[follow] = np.maximum(opened[follow], 0.0)
    fn = np.where(active, fn, 0.0)
    shear[~active] = 0.0
    force = nrm * fn[:, None] + shear
    arm = cross(nrm, shear)
    # Exact zeros (not -0.0) for pairs that do not act, as the LAMMPS adapter's C kernel.
    force[~active] = 0.0
    arm[~active] = 0.0
    return PairStep(nrm, fn, force, arm, active, tension, shear_break, overlap)
