"""Unit tests of dem.py's relaxation against dem-proc's rules (run by
tests/tests/external_engines.rs with the interpreter of target/python-dem-venv; standalone:
`target/python-dem-venv/bin/python examples/python_dem/test_dem.py`)."""

from __future__ import annotations

import math
import os
import sys
import unittest

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from dem import BondedAggregate  # noqa: E402
from drysim_peer import DEM_DEFAULTS, relax_ramped  # noqa: E402

R = 0.18e-3
# Particles of triangle_and_pair (dem/tests/bonded_aggregate.rs): Q, U on the bottom wall, P on
# top of them (bonds Q-P, U-P, Q-U), and the pair S apart (one bond).
Q, U, P = 0, 1, 2


def triangle_and_pair() -> tuple[np.ndarray, np.ndarray]:
    d = 2.0 * R * (1.0 - 1e-9)
    centres = np.array(
        [
            [0.0, 0.0, R],
            [d, 0.0, R],
            [0.5 * d, 0.0, R + 0.5 * math.sqrt(3.0) * d],
            [3.0 * d, 0.0, R],
            [4.0 * d, 0.0, R],
        ]
    )
    return centres, np.full(5, R)


def broken_pairs(broken, agg) -> list[tuple[int, int]]:
    return [tuple(int(p) for p in agg.bond_pairs[k]) for k, _, _ in broken]


class FollowCascades(unittest.TestCase):
    """dem-proc's `a_cascade_started_by_a_break_is_followed_to_its_end_with_follow_cascades`
    on dem.py: P pulled by F at 150 deg from +x, Q and U anchored by 3 T each, the pair pressed
    onto the wall by A per sphere. Load 1 (F = 0.75 T, A = 1500 T, ramped) sets a large force
    scale for the absolute criterion; load 2 (F = 2.5 T, A = 30 T) breaks U-P, after which P
    rolls about Q until Q-P breaks thousands of iterations later. The absolute criterion stops
    the relaxation after the first break unless `follow_cascades` refuses it."""

    def run_case(self, follow_cascades: bool):
        centres, radii = triangle_and_pair()
        cfg = dict(DEM_DEFAULTS, strength_scale=1e-3, follow_cascades=follow_cascades)
        agg = BondedAggregate(centres, radii, cfg)
        self.assertEqual(agg.n_bonds, 4)
        t = agg.weakest

        def load(f: float, a: float) -> np.ndarray:
            c, s = math.cos(math.radians(150.0)), math.sin(math.radians(150.0))
            anchor = 3.0 * t
            return np.array(
                [[0, 0, -anchor], [0, 0, -anchor], [c * f, 0, s * f], [0, 0, -a], [0, 0, -a]]
            )

        first = relax_ramped(load(0.75 * t, 1500.0 * t), 30, agg.apply_load, agg.relax)
        self.assertTrue(first[1], "the first load converged")
        self.assertEqual(first[4], [], "the first load breaks nothing")
        self.assertGreater(agg.force_scale_reached, 200.0 * t)
        agg.apply_load(load(2.5 * t, 30.0 * t))
        return agg, agg.relax()

    def test_the_absolute_criterion_ends_the_relaxation_after_the_first_break(self):
        agg, (_, converged, xi, _, broken) = self.run_case(False)
        self.assertEqual(broken_pairs(broken, agg), [(U, P)])
        self.assertTrue(converged)
        self.assertGreaterEqual(xi, DEM_DEFAULTS["unbalanced_force_tolerance"], "not by xi")

    def test_follow_cascades_follows_the_swing_to_the_second_break(self):
        agg, (_, converged, xi, _, broken) = self.run_case(True)
        self.assertEqual(broken_pairs(broken, agg), [(U, P), (Q, P)])
        self.assertTrue(converged)
        self.assertLess(xi, DEM_DEFAULTS["unbalanced_force_tolerance"], "ended by xi")


class ContactAfterBreak(unittest.TestCase):
    """dem-proc's `PairState::follow_opening` on dem.py: a broken bond's contact between two
    spheres bonded at overlap d0, opened to d0 - 2e-10 m, then closed to d0 - 1e-10 m, then
    opened past touching. With "reformed" the zero-force overlap follows the opening (so the
    pair pushes back from there); with "bonding-overlap" it stays d0 (no force until then)."""

    D0 = 1e-9

    def opened_and_closed(self, rule: str):
        d = 2.0 * R - self.D0
        centres = np.array([[0.0, 0.0, R], [d, 0.0, R]])
        cfg = dict(DEM_DEFAULTS, contact_after_break=rule)
        agg = BondedAggregate(centres, np.full(2, R), cfg)
        self.assertEqual(agg.n_bonds, 1)
        self.assertAlmostEqual(agg.ref_bonds[0] / self.D0, 1.0, delta=1e-6)
        agg.intact_bonds[:] = False  # broken (in tension: the pair was pulled apart)
        seen = []
        for overlap in (self.D0 - 2e-10, self.D0 - 1e-10, -1e-9):
            agg.pos[:] = [[0.0, 0.0, R], [2.0 * R - overlap, 0.0, R]]
            agg.vel[:] = 0.0
            agg.step(False)
            normal_force = agg._pair_forces(
                np.array([0]), np.array([1]), agg.kn_bonds, agg.ref_bonds, agg.shear_bonds,
                agg.intact_bonds,
            )[2][0]
            seen.append((float(agg.ref_bonds[0]), float(normal_force)))
        return agg, seen

    def test_reformed_follows_the_opening_and_pushes_back_from_there(self):
        agg, seen = self.opened_and_closed("reformed")
        (opened, _), (kept, pushed), (apart, _) = seen
        self.assertAlmostEqual(opened / (self.D0 - 2e-10), 1.0, delta=1e-6)
        self.assertEqual(kept, opened, "closing does not move the reference")
        self.assertAlmostEqual(pushed / (agg.kn_bonds[0] * 1e-10), 1.0, delta=1e-5)
        self.assertEqual(apart, 0.0, "never below touching")

    def test_bonding_overlap_keeps_the_reference(self):
        agg, seen = self.opened_and_closed("bonding-overlap")
        for reference, normal_force in seen:
            self.assertEqual(reference, agg.ref_bonds[0])
            self.assertAlmostEqual(reference / self.D0, 1.0, delta=1e-6)
            self.assertLess(normal_force, 0.0, "no compression before the bonding overlap")


if __name__ == "__main__":
    unittest.main()
