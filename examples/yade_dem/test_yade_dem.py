"""Checks of the Yade peer against model.md section 7 and dem-proc's rules (docs/yade-reference.md).

Run with the venv's interpreter (examples/yade_dem/check.sh does, and skips when Yade is not
installed): target/yade-venv/bin/python -m unittest examples/yade_dem/test_yade_dem.py
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import types
import unittest

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..", "..")
sys.path.insert(0, HERE)

import jcfpm_dem  # noqa: E402
from drysim_peer import BREAK_TENSION, DEM_DEFAULTS, read_packing, relax_ramped  # noqa: E402

R = 1e-4  # m
BOND_OVERLAP = 1e-8  # m, the two-sphere packing's overlap at bonding


def options(**kw):
    base = dict(xi_denominator="all", max_force_tolerance=0.0, absolute_fallback=False)
    base.update(kw)
    return types.SimpleNamespace(**base)


def dem(**kw):
    cfg = dict(DEM_DEFAULTS)
    cfg.update(kw)
    return cfg


def cfg_tolerance(agg):
    return agg.cfg["unbalanced_force_tolerance"]


def pair():
    """Two equal spheres, one on the other, touching with BOND_OVERLAP. Vertical, so that only
    the bottom wall bounds the pair along the load (self-balanced loads leave it unloaded)."""
    centres = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2 * R - BOND_OVERLAP]])
    return centres, np.array([R, R])


class BondedPacking(unittest.TestCase):
    def setUp(self):
        self.work = tempfile.mkdtemp(prefix="yade-test-")
        self.addCleanup(shutil.rmtree, self.work, True)

    def test_bonds_are_the_touching_pairs_of_the_packing(self):
        centres, radii = read_packing(os.path.join(ROOT, "configs", "packings", "mono100.csv"))
        agg = jcfpm_dem.YadeAggregate(centres, radii, dem(), options(), self.work)
        touching = set()
        for a in range(len(radii)):
            d = np.linalg.norm(centres[a + 1 :] - centres[a], axis=1)
            touching |= {(a, a + 1 + k) for k in np.nonzero(d <= radii[a] + radii[a + 1 :])[0]}
        self.assertGreater(len(touching), 100)
        self.assertEqual(set(map(tuple, agg.bond_pairs.tolist())), touching)
        # Every particle without a bond is held from the start.
        lonely = set(range(len(radii))) - {p for ab in touching for p in ab}
        self.assertEqual(set(np.nonzero(agg.held)[0].tolist()), lonely)

    def test_stiffness_and_strength_are_model_md_7s(self):
        centres, radii = pair()
        cfg = dem(strength_scale=1e-3)
        agg = jcfpm_dem.YadeAggregate(centres, radii, cfg, options(), self.work)
        self.assertEqual(agg.n_bonds, 1)
        phys = agg.O.interactions[0, 1].phys
        kn = 2 * cfg["young_modulus"] * R * R / (2 * R)
        area = math.pi * R * R
        self.assertAlmostEqual(phys.kn / kn, 1.0, places=12)
        self.assertAlmostEqual(phys.ks / phys.kn, cfg["stiffness_ratio"], places=12)
        self.assertAlmostEqual(phys.FnMax / (cfg["tensile_strength"] * 1e-3 * area), 1.0, places=12)
        self.assertAlmostEqual(phys.FsMax / (cfg["cohesion"] * 1e-3 * area), 1.0, places=12)
        self.assertAlmostEqual(phys.tanFrictionAngle, math.tan(math.radians(30.0)), places=12)
        self.assertAlmostEqual(phys.initD, BOND_OVERLAP, delta=1e-15)  # force-free at bonding
        # The walls at the extents: the lower sphere touches the bottom wall with zero overlap;
        # push it in and read the wall stiffness.
        agg.O.bodies[0].state.pos = (0.0, 0.0, -1e-9)
        agg.O.step()
        walls = [i for i in agg.O.interactions if max(i.id1, i.id2) >= 2 and i.isReal]
        stiff = [i.phys.kn for i in walls if min(i.id1, i.id2) == 0]
        self.assertTrue(stiff)
        for k in stiff:
            self.assertAlmostEqual(k / (2 * cfg["young_modulus"] * R), 1.0, places=9)
        self.assertTrue(all(i.phys.tangensOfFrictionAngle == 0.0 for i in walls))


class Loading(unittest.TestCase):
    def setUp(self):
        self.work = tempfile.mkdtemp(prefix="yade-test-")
        self.addCleanup(shutil.rmtree, self.work, True)

    def pull(self, fraction, **opts):
        """Pulls the pair apart with +-fraction x F_n,max, ramped over 30 increments."""
        centres, radii = pair()
        cfg = dem(strength_scale=1e-3, unbalanced_force_tolerance=1e-4, first_load_increments=30)
        agg = jcfpm_dem.YadeAggregate(centres, radii, cfg, options(**opts), self.work)
        fmax = agg.O.interactions[0, 1].phys.FnMax
        forces = np.array([[0, 0, -fraction * fmax], [0, 0, fraction * fmax]])
        out = relax_ramped(forces, 30, agg.apply_load, agg.relax)
        return agg, out, fmax

    def test_a_ramped_load_below_the_strength_reaches_the_static_stretch(self):
        agg, (its, converged, xi, util, broken), fmax = self.pull(0.8)
        self.assertTrue(converged)
        self.assertEqual(broken, [])
        phys = agg.O.interactions[0, 1].phys
        stretch = phys.initD - agg.O.interactions[0, 1].geom.penetrationDepth
        self.assertAlmostEqual(stretch / (0.8 * fmax / phys.kn), 1.0, delta=1e-3)
        self.assertAlmostEqual(util, 0.8, delta=1e-3)
        # dem-proc's xi averages the force-carrying interactions only, Yade's every real one
        # (issue 18, cause 3): here the side walls touch both spheres at zero overlap, real
        # interactions without force, so the two differ by exactly that count.
        from yade import utils

        real = [i for i in agg.O.interactions if i.isReal]
        carrying = [i for i in real if (i.phys.normalForce + i.phys.shearForce).norm() > 0]
        self.assertLess(len(carrying), len(real))
        xi = utils.unbalancedForce()
        self.assertLess(xi, cfg_tolerance(agg))
        self.assertAlmostEqual(agg._xi_loaded() / (xi * len(carrying) / len(real)), 1.0, places=12)

    def test_the_absolute_fallback_compares_the_residual_with_the_previous_equilibrium(self):
        # dem-proc's second rule (docs/dem.md "Convergence"): F_ref is xi's denominator at the
        # end of the previous converged relaxation; a later relaxation may end when the mean
        # residual is below tolerance x F_ref.
        agg, (_, converged, *_), fmax = self.pull(0.8, absolute_fallback=True)
        self.assertTrue(converged)
        real = [i for i in agg.O.interactions if i.isReal]
        mean_force = sum((i.phys.normalForce + i.phys.shearForce).norm() for i in real) / len(real)
        self.assertAlmostEqual(agg.force_scale_reached / mean_force, 1.0, places=9)
        f_ref = agg.force_scale_reached
        agg.apply_load(np.zeros((2, 3)))  # unload: the forces vanish with the residuals
        its, converged, xi, _, _ = agg.relax()
        self.assertTrue(converged)
        tol = cfg_tolerance(agg)
        self.assertTrue(xi < tol or agg._mean_resultant() < tol * f_ref, (xi, its))

    def test_a_load_above_the_strength_breaks_in_tension_and_holds_both_spheres(self):
        agg, (its, converged, xi, util, broken), _ = self.pull(1.2)
        self.assertEqual([(k, mode) for k, mode, _ in broken], [(0, BREAK_TENSION)])
        self.assertTrue(agg.held.all())
        before = [tuple(agg.O.bodies[p].state.pos) for p in (0, 1)]
        agg.apply_load(np.full((2, 3), 1.0))  # held: no force applied, nothing moves
        agg.relax()
        self.assertEqual([tuple(agg.O.bodies[p].state.pos) for p in (0, 1)], before)

    def test_yade_re_forms_a_broken_contact_and_never_erase_keeps_the_bonding_distance(self):
        # JCFpm's documented initD: the distance at first contact detection. After a tensile
        # break the interaction is erased and re-formed at the overlap of that moment
        # (contact_after_break = "reformed"), unless neverErase keeps it (and its bonding
        # initD): "bonding-overlap", dem-proc's earlier default.
        for rule in ("reformed", "bonding-overlap"):
            keep = same = rule == "bonding-overlap"
            centres, radii = pair()
            cfg = dem(strength_scale=1e-3, contact_after_break=rule)
            agg = jcfpm_dem.YadeAggregate(centres, radii, cfg, options(), self.work)
            O = agg.O
            agg._watching = False  # keep both spheres free after the break
            fmax = O.interactions[0, 1].phys.FnMax
            O.forces.setPermF(1, (0, 0, 2 * fmax))
            O.forces.setPermF(0, (0, 0, -2 * fmax))
            for _ in range(400):
                O.step()
                i = O.interactions[0, 1] if O.interactions.has(0, 1) else None
                if i is not None and i.isReal and not i.phys.isCohesive:
                    break
            else:
                self.fail("the bond did not break")
            for _ in range(3):
                O.step()
            i = O.interactions[0, 1] if O.interactions.has(0, 1) else None
            if i is not None and i.isReal:
                self.assertEqual(abs(i.phys.initD - BOND_OVERLAP) < 1e-15, same, keep)
            else:
                self.assertFalse(keep)


class Refusals(unittest.TestCase):
    def serve(self, config_text, env=None):
        work = tempfile.mkdtemp(prefix="yade-test-")
        self.addCleanup(shutil.rmtree, work, True)
        config = os.path.join(work, "config.toml")
        with open(config, "w") as f:
            f.write(config_text)
        packing = os.path.join(ROOT, "configs", "packings", "mono100.csv")
        return subprocess.run(
            [sys.executable, os.path.join(HERE, "jcfpm_dem.py"), "serve", "--run-id", "t1",
             "--config", config, "--packing", packing, "--work-dir", work],
            capture_output=True, text=True, env={**os.environ, **(env or {})}, timeout=120,
        )

    def test_two_way_coupling_is_refused_with_exit_code_3(self):
        out = self.serve('[coupling]\nmode = "two-way"\n')
        self.assertEqual(out.returncode, 3, out.stderr)
        self.assertIn("one-way coupling only", out.stderr)

    def test_the_implicit_relaxation_is_refused_with_exit_code_3(self):
        out = self.serve('[dem]\nrelaxation = "implicit"\n')
        self.assertEqual(out.returncode, 3, out.stderr)
        self.assertIn("explicit", out.stderr)

    def test_a_missing_yade_is_named_with_exit_code_3(self):
        out = self.serve("", env={"DRYSIM_YADE_PY": "/nonexistent"})
        self.assertEqual(out.returncode, 3, out.stderr)
        self.assertIn("Yade is not installed", out.stderr)


if __name__ == "__main__":
    unittest.main()
