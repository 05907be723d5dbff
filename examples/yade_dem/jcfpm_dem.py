#!/usr/bin/env python3
"""Yade's JCFpm in the DEM role of a drysim coupled run (the thesis' own DEM as a reference).

The physics is Yade's: spheres of a JCFpmMat, bonds made by Ip2_JCFpmMat_JCFpmMat_JCFpmPhys at
the pairs touching in the packing, Law2_ScGeom_JCFpmPhys_JointedCohesiveFrictionalPM for bonds
and broken bonds, NewtonIntegrator with Cundall's local damping, and equilibrium when Yade's
unbalancedForce() (thesis Eq. 6.10) drops below [dem] unbalanced_force_tolerance. The adapter
only sets Yade up with drysim's parameters (model.md section 7, docs/dem.md) and does what
dem-proc does around the relaxation:

- materials from [dem]: young_modulus, stiffness_ratio (JCFpmMat.poisson is the ks/kn ratio for
  this Ip2), friction_angle_deg, tensile_strength and cohesion times strength_scale (JCFpm's
  cross-section is pi min(R)^2, as model.md's); forces times force_scale;
- masses and time step as dem-proc's (density, density_scaling, time_step_safety);
- frictionless, non-cohesive walls at the packing extents (bottom and four sides, top open),
  stiffness 2 E R as dem-proc's rigid walls;
- the first load raised over first_load_increments, each increment relaxed (drysim_peer's
  run_coupling and relax_ramped);
- a particle without an intact bond is held from that iteration on (no force, does not move).

Broken bonds are reported with their particle ids, JCFpm's mode (its tensile / shear crack
counters) and the coupling step. `[dem] contact_after_break` chooses JCFpm's neverErase:
"reformed" is Yade's own behaviour (a broken bond's contact erased when the spheres separate and
re-formed at the overlap of that moment), "bonding-overlap" (dem-proc's earlier default) keeps the
bonding distance as its zero-force point (neverErase = True). Options for the cause studies of
issue 18 (defaults = Yade's own behaviour): `--max-force-tolerance X` also
requires unbalancedForce(useMaxForce=True) < X; `--xi-denominator loaded` counts only
force-carrying interactions in xi and leaves held particles out, as dem-proc does;
`--absolute-fallback` adds dem-proc's second stopping rule (mean residual below tolerance x the
previous equilibrium's mean interaction force).

Run by the orchestrator through run-yade.sh: `run-yade.sh [options] serve --run-id ... --config
... --packing ... --work-dir ...`. Yade must be installed (examples/yade_dem/setup.sh).
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
# The protocol module of the Python peer, imported where it lives (one protocol implementation).
sys.path.insert(0, os.path.join(HERE, "..", "python_dem"))

import numpy as np  # noqa: E402

from drysim_peer import (  # noqa: E402
    BREAK_SHEAR,
    BREAK_TENSION,
    BREAK_UNKNOWN,
    EXIT_CONFIG,
    EXIT_FAILURE,
    DemPeer,
    PeerError,
    Setup,
    fail,
    read_config,
    read_packing,
    run_coupling,
    serve_arguments,
    write_run_files,
)

# Where Debian's yade (the double-precision build the `yade` command runs) keeps its modules.
YADE_PY_DEFAULT = "/usr/lib/x86_64-linux-gnu/yade-double/py"
YADE_VERSION = "2023.02a"
# Ip2_FrictMat_FrictMat_FrictPhys gives kn = 2 E1 R1 E2 R2 / (E1 R1 + E2 R2), and
# Ig2_Wall_Sphere_ScGeom takes the wall's equivalent radius equal to the sphere's: a wall
# modulus this many times the spheres' gives kn = 2 E R (dem-proc's rigid wall) to 12 digits.
RIGID_WALL_MODULUS_RATIO = 1e12


def import_yade():
    """Yade's Python modules, or a PeerError saying how to install them."""
    path = os.environ.get("DRYSIM_YADE_PY", YADE_PY_DEFAULT)
    sys.path.insert(1, path)
    try:
        import yade  # noqa: F401
        from yade import O, utils, wrapper
    except ImportError as e:
        raise PeerError(
            f"Yade is not installed (no yade module under {path}: {e}); run "
            "examples/yade_dem/setup.sh (apt-get install yade=2023.02a-1)",
            EXIT_CONFIG,
        ) from e
    version = getattr(getattr(yade, "config", None), "version", "?")
    if version != YADE_VERSION:
        print(f"WARN Yade {version}; the adapter is tested with {YADE_VERSION}", file=sys.stderr)
    return O, utils, wrapper, version


def refuse_unsupported(cfg: dict) -> None:
    """Settings the adapter cannot honour end the run with exit code 3 before anything runs."""
    if cfg["coupling"]["mode"] != "one-way":
        raise PeerError(
            "[coupling] mode = \"two-way\": the Yade adapter supports one-way coupling only "
            "(the thesis' scheme; two-way needs positions back, which it does not send)",
            EXIT_CONFIG,
        )
    dem = cfg["dem"]
    if dem.get("relaxation", "explicit") != "explicit":
        raise PeerError(
            f"[dem] relaxation = {dem['relaxation']!r}: Yade relaxes by explicit damped "
            "dynamics only (use \"explicit\")",
            EXIT_CONFIG,
        )
    if dem["bond_detection_factor"] < 1.0:
        raise PeerError(
            f"[dem] bond_detection_factor = {dem['bond_detection_factor']}: Yade's "
            "interactionDetectionFactor cannot be below 1",
            EXIT_CONFIG,
        )


class YadeAggregate:
    """The bonded packing in a Yade scene and its quasi-static relaxation."""

    def __init__(self, centres, radii, dem: dict, options, work_dir: str):
        O, utils, w, self.version = import_yade()
        self.O, self.w = O, w
        self.cfg = dem
        self.options = options
        n = len(radii)
        self.n = n
        self.r = radii.copy()
        E = dem["young_modulus"]
        scale = dem["strength_scale"]
        O.reset()
        sphere_mat = O.materials.append(
            w.JCFpmMat(
                young=E,
                poisson=dem["stiffness_ratio"],
                frictionAngle=math.radians(dem["friction_angle_deg"]),
                tensileStrength=dem["tensile_strength"] * scale,
                cohesion=dem["cohesion"] * scale,
                density=dem["density"],
                label="bonded",
            )
        )
        wall_mat = O.materials.append(
            w.FrictMat(
                young=E * RIGID_WALL_MODULUS_RATIO,
                poisson=0.0,
                frictionAngle=0.0,
                density=dem["density"],
                label="wall",
            )
        )
        # Masses and time step as dem-proc's (docs/dem.md "Time step", "Density scaling").
        mass = dem["density"] * 4.0 / 3.0 * math.pi * self.r**3
        t_crit = np.sqrt(mass / (2.0 * E * self.r))
        if dem["density_scaling"]:
            t = float(t_crit.max())
            mass = np.maximum(mass, t * t * 2.0 * E * self.r)
        else:
            t = float(t_crit.min())
        self.dt = dem["time_step_safety"] * t
        ids = []
        for c, rad, m in zip(centres.tolist(), self.r.tolist(), mass.tolist()):
            b = utils.sphere(c, rad, material=sphere_mat)
            b.state.mass = m
            inertia = 0.4 * m * rad * rad
            b.state.inertia = (inertia, inertia, inertia)
            ids.append(O.bodies.append(b))
        if ids != list(range(n)):
            raise PeerError("Yade did not number the spheres 0..N-1", EXIT_FAILURE)
        lo = (centres - self.r[:, None]).min(axis=0)
        hi = (centres + self.r[:, None]).max(axis=0)
        for axis, at in ((0, lo[0]), (0, hi[0]), (1, lo[1]), (1, hi[1]), (2, lo[2])):
            O.bodies.append(utils.wall(float(at), axis=axis, sense=0, material=wall_mat))
        factor = dem["bond_detection_factor"]
        self.cracks_key = os.path.join(work_dir, "yade")
        O.engines = [
            w.ForceResetter(),
            w.InsertionSortCollider(
                [w.Bo1_Sphere_Aabb(aabbEnlargeFactor=factor, label="aabb"), w.Bo1_Wall_Aabb()]
            ),
            w.InteractionLoop(
                [
                    w.Ig2_Sphere_Sphere_ScGeom(interactionDetectionFactor=factor, label="ig2"),
                    w.Ig2_Wall_Sphere_ScGeom(),
                ],
                [w.Ip2_JCFpmMat_JCFpmMat_JCFpmPhys(cohesiveTresholdIteration=1), w.Ip2_FrictMat_FrictMat_FrictPhys()],
                [
                    # [dem] contact_after_break: JCFpm's own behaviour (neverErase = False) is
                    # "reformed", a broken bond's interaction erased when the spheres separate
                    # and re-formed at the overlap of that moment; neverErase keeps it and its
                    # bonding initD, dem-proc's "bonding-overlap" (issue 18 cause 1).
                    w.Law2_ScGeom_JCFpmPhys_JointedCohesiveFrictionalPM(
                        neverErase=dem["contact_after_break"] == "bonding-overlap", label="law"
                    ),
                    w.Law2_ScGeom_FrictPhys_CundallStrack(),
                ],
            ),
            # Between the forces and the integration: a bond broken in this iteration holds its
            # particle before it moves (dem-proc's rule).
            w.PyRunner(command="_drysim_after_forces()", iterPeriod=1, label="watch"),
            w.NewtonIntegrator(damping=dem["local_damping"], label="newton"),
        ]
        O.dt = self.dt
        # The first iteration makes the interactions (cohesive: iteration < threshold 1) at
        # the enlarged detection distance; afterwards contacts are detected at touching only.
        self._watching = False
        self.error = None
        import builtins

        builtins._drysim_after_forces = self._after_forces
        O.run(1, True)
        aabb = [e for e in O.engines[1].boundDispatcher.functors if e.label == "aabb"][0]
        aabb.aabbEnlargeFactor = -1.0
        O.engines[2].geomDispatcher.functors[0].interactionDetectionFactor = 1.0
        pairs = []
        for i in O.interactions:
            if i.id1 < n and i.id2 < n and i.isReal and isinstance(i.phys, w.JCFpmPhys):
                if i.phys.isCohesive:
                    pairs.append((min(i.id1, i.id2), max(i.id1, i.id2)))
        pairs.sort()
        self.bond_pairs = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        self.n_bonds = len(pairs)
        self.intact = np.ones(self.n_bonds, dtype=bool)
        self.bond_count = np.bincount(self.bond_pairs.reshape(-1), minlength=n)
        area = math.pi * np.minimum(self.r[self.bond_pairs[:, 0]], self.r[self.bond_pairs[:, 1]]) ** 2
        self.weakest = (
            float((dem["tensile_strength"] * scale * area).min()) if self.n_bonds else math.inf
        )
        self.law = O.engines[2].lawDispatcher.functors[0]
        self.cracks_seen = (0, 0)
        self.held = np.zeros(n, dtype=bool)
        self.external = np.zeros((n, 3))
        self.broken_now: list[tuple[int, int, tuple]] = []
        self.iterations_total = 0
        # dem-proc's F_ref: xi's denominator at the end of the previous converged relaxation.
        self.force_scale_reached = 0.0
        # The most real interactions without force seen by --xi-denominator loaded.
        self.zero_force_seen = 0
        self._hold(np.nonzero(self.bond_count == 0)[0])
        self._watching = True

    # -- held particles and broken bonds -----------------------------------------------------

    def _hold(self, particles) -> None:
        """Held from now on: no external force, not integrated, at rest (one-way)."""
        for p in particles:
            p = int(p)
            if self.held[p]:
                continue
            self.held[p] = True
            b = self.O.bodies[p]
            b.state.blockedDOFs = "xyzXYZ"
            b.state.vel = (0.0, 0.0, 0.0)
            b.state.angVel = (0.0, 0.0, 0.0)
            self.O.forces.setPermF(p, (0.0, 0.0, 0.0))

    def _after_forces(self) -> None:
        """Runs every iteration between InteractionLoop and NewtonIntegrator: when JCFpm's crack
        counters moved, finds the bonds that lost cohesion, their mode and holds particles
        left without a bond."""
        if not self._watching:
            return
        tens, shear = self.law.nbTensCracks, self.law.nbShearCracks
        if (tens, shear) == self.cracks_seen:
            return
        d_tens, d_shear = tens - self.cracks_seen[0], shear - self.cracks_seen[1]
        self.cracks_seen = (tens, shear)
        newly = []
        for k in np.nonzero(self.intact)[0]:
            a, b = (int(v) for v in self.bond_pairs[k])
            inter = self.O.interactions[a, b] if self.O.interactions.has(a, b) else None
            if inter is None or not inter.isReal or not inter.phys.isCohesive:
                newly.append(int(k))
        if len(newly) != d_tens + d_shear:
            # Raised after O.run returns: an exception inside a PyRunner does not stop Yade.
            self.error = (
                f"JCFpm counted {d_tens + d_shear} new cracks but {len(newly)} bonds lost "
                "cohesion in one iteration"
            )
            self._watching = False
            return
        modes = self._modes(newly, d_tens, d_shear)
        for k, mode in zip(newly, modes):
            self.intact[k] = False
            a, b = (int(v) for v in self.bond_pairs[k])
            self.bond_count[a] -= 1
            self.bond_count[b] -= 1
            pa = np.array(self.O.bodies[a].state.pos)
            pb = np.array(self.O.bodies[b].state.pos)
            d = pb - pa
            dist = float(np.linalg.norm(d))
            overlap = self.r[a] + self.r[b] - dist
            at = pa + d / dist * (self.r[a] - 0.5 * overlap)
            self.broken_now.append((k, mode, tuple(float(v) for v in at)))
        self._hold([p for k in newly for p in self.bond_pairs[k] if self.bond_count[p] == 0])

    def _modes(self, newly, d_tens, d_shear):
        """JCFpm's mode of each newly broken bond. Its counters say how many of each; when both
        moved in one iteration (not met in the runs of docs/yade-reference.md), a bond whose
        interaction is gone separated (tension) and one still in contact slid (shear); if that
        does not add up (with neverErase nothing is gone), the modes are unknown."""
        if d_shear == 0:
            return [BREAK_TENSION] * len(newly)
        if d_tens == 0:
            return [BREAK_SHEAR] * len(newly)
        modes = []
        for k in newly:
            a, b = (int(v) for v in self.bond_pairs[k])
            gone = not self.O.interactions.has(a, b) or not self.O.interactions[a, b].isReal
            modes.append(BREAK_TENSION if gone else BREAK_SHEAR)
        if modes.count(BREAK_TENSION) == d_tens:
            return modes
        print(f"WARN {len(newly)} bonds broke in one iteration in both modes: mode unknown",
              file=sys.stderr, flush=True)
        return [BREAK_UNKNOWN] * len(newly)

    # -- load and relaxation ---------------------------------------------------------------------

    def apply_load(self, forces) -> None:
        """Sets (does not accumulate) each particle's external force; held particles get none."""
        self.external = np.where(self.held[:, None], 0.0, forces)
        setp = self.O.forces.setPermF
        for p, f in enumerate(self.external.tolist()):
            setp(p, tuple(f))

    def _xi(self) -> tuple[float, float]:
        """(xi, the largest-force ratio) as the stopping rule in use reads them."""
        from yade import utils

        if self.options.xi_denominator == "all":
            xi = utils.unbalancedForce()
        else:
            xi = self._xi_loaded()
        big = utils.unbalancedForce(True) if self.options.max_force_tolerance else 0.0
        return xi, big

    def _xi_loaded(self) -> float:
        """dem-proc's xi: mean |resultant| over the particles not held (Yade's numerator too:
        held spheres are not dynamic) over the mean |F| of the interactions that carry force.
        Yade's denominator averages over every real interaction, so this is unbalancedForce()
        x (force-carrying / real). Counting them is a Python loop over the interactions, done
        only when it can decide: with at least half of them carrying force (checked), xi at
        or above twice the tolerance stays above it."""
        from yade import utils

        xi = utils.unbalancedForce()
        if xi >= 2.0 * self.cfg["unbalanced_force_tolerance"]:
            return xi
        real = carrying = 0
        for i in self.O.interactions:
            if i.isReal:
                real += 1
                if (i.phys.normalForce + i.phys.shearForce).norm() > 0.0:
                    carrying += 1
        if real == 0 or carrying == 0:
            return xi
        if 2 * carrying < real:
            self.error = f"only {carrying} of {real} interactions carry force: xi screen invalid"
        self.zero_force_seen = max(self.zero_force_seen, real - carrying)
        return xi * carrying / real

    def _mean_resultant(self) -> float:
        """Mean |resultant| over the particles not held (xi's numerator, Yade's and dem-proc's)."""
        f = self.O.forces.f
        moving = np.nonzero(~self.held)[0]
        return sum(f(int(p)).norm() for p in moving) / len(moving) if len(moving) else 0.0

    def _mean_interaction_force(self, xi: float) -> float:
        """Mean |F| over the interactions (xi's denominator), from xi where it is finite."""
        if 0.0 < xi < math.inf:
            return self._mean_resultant() / xi
        forces = [
            (i.phys.normalForce + i.phys.shearForce).norm() for i in self.O.interactions if i.isReal
        ]
        return sum(forces) / len(forces) if forces else 0.0

    def max_utilisation(self) -> float:
        """Largest |F_n| / F_n,max over the intact bonds (a tensile stretch; JCFpm's FnMax)."""
        O = self.O
        best = 0.0
        for k in np.nonzero(self.intact)[0]:
            a, b = (int(v) for v in self.bond_pairs[k])
            phys = O.interactions[a, b].phys
            if phys.FnMax > 0:
                best = max(best, phys.normalForce.norm() / phys.FnMax)
        return best

    # The engine side of drysim_peer.run_coupling (apply_load above).
    def positions(self) -> np.ndarray:
        """The centres (N, 3), m."""
        return np.array([self.O.bodies[p].state.pos for p in range(self.n)])

    def intact_count(self) -> int:
        return int(self.intact.sum())

    def relax(self):
        """Runs until xi < tolerance (checked after the first iteration and every
        check_interval), or max_iterations; returns dem.py's tuple."""
        tol = self.cfg["unbalanced_force_tolerance"]
        interval = self.cfg["check_interval"]
        cap = self.cfg["max_iterations"]
        tol_max = self.options.max_force_tolerance
        self.broken_now = []
        done, converged, xi = 0, False, math.inf
        while done < cap:
            chunk = 1 if done == 0 else min(interval - done % interval, cap - done)
            for _ in range(chunk):  # O.step(): no thread start and wait as in O.run(n, True)
                self.O.step()
            done += chunk
            if self.error:
                raise PeerError(self.error, EXIT_FAILURE)
            xi, big = self._xi()
            if self.error:
                raise PeerError(self.error, EXIT_FAILURE)
            if xi < tol and (not tol_max or big < tol_max):
                converged = True
            elif (
                self.options.absolute_fallback
                and self.force_scale_reached > 0.0
                # dem-proc's follow_cascades: no absolute stop once a bond broke in this
                # relaxation (drysim_peer.relaxation_converged).
                and not (self.cfg["follow_cascades"] and self.broken_now)
            ):
                converged = self._mean_resultant() < tol * self.force_scale_reached
            if converged:
                if self.options.absolute_fallback:
                    self.force_scale_reached = self._mean_interaction_force(xi)
                break
        self.iterations_total += done
        util = self.max_utilisation()
        broken, self.broken_now = self.broken_now, []
        return done, converged, xi, util, broken


def add_options(parser) -> None:
    parser.add_argument(
        "--max-force-tolerance",
        type=float,
        default=0.0,
        help="also require Yade's unbalancedForce(useMaxForce=True) below this (issue 18, "
        "cause 2); 0 = Yade's mean rule alone",
    )
    parser.add_argument(
        "--xi-denominator",
        choices=["all", "loaded"],
        default="all",
        help="all: Yade's unbalancedForce(); loaded: dem-proc's xi (force-carrying "
        "interactions only, held particles excluded) (issue 18, cause 3)",
    )
    parser.add_argument(
        "--absolute-fallback",
        action="store_true",
        help="dem-proc's second stopping rule (docs/dem.md \"Convergence\"): also converged "
        "when the mean unbalanced force is below tolerance x the mean interaction force at the "
        "end of the previous converged relaxation",
    )


def serve(args) -> int:
    cfg = read_config(args.config)
    refuse_unsupported(cfg)
    centres, radii = read_packing(args.packing)
    t = time.perf_counter()
    aggregate = YadeAggregate(centres, radii, cfg["dem"], args, args.work_dir)
    timings = {"bonding": time.perf_counter() - t, "relax": 0.0, "exchange": 0.0, "output": 0.0}
    print(
        f"INFO Yade {aggregate.version} JCFpm: {len(radii)} particles, {aggregate.n_bonds} "
        f"bonds, {int(aggregate.held.sum())} held, dt = {aggregate.dt:.3e} s, stop: xi "
        f"({args.xi_denominator}) < {cfg['dem']['unbalanced_force_tolerance']}"
        + (f", max ratio < {args.max_force_tolerance}" if args.max_force_tolerance else "")
        + f", contact after break: {cfg['dem']['contact_after_break']}"
        + (" (neverErase)" if cfg["dem"]["contact_after_break"] == "bonding-overlap" else "")
        + (", dem-proc's absolute fallback" if args.absolute_fallback else ""),
        file=sys.stderr,
        flush=True,
    )
    setup = Setup.from_config(cfg, centres, radii, aggregate.n_bonds)
    with DemPeer.connect(args.run_id, setup) as peer:
        steps = run_coupling(peer, aggregate, cfg["dem"], timings)
    write_run_files(args.work_dir, aggregate.positions(), timings)
    # Not timings: the orchestrator reads timings.json as seconds.
    with open(os.path.join(args.work_dir, "yade-run.json"), "w") as f:
        run = {"yade": aggregate.version, "iterations": aggregate.iterations_total,
               "zero_force_interactions_seen": aggregate.zero_force_seen,
               "options": {k: v for k, v in vars(args).items() if k not in ("command",)}}
        json.dump(run, f, indent=2)
    print(f"INFO run finished: {steps} steps", file=sys.stderr, flush=True)
    return 0


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    args = serve_arguments(argv, "Yade JCFpm DEM peer for drysim (PROTOCOL.md)", add_options)
    try:
        return serve(args)
    except PeerError as e:
        return fail(str(e), e.code)
    except Exception as e:  # a bug: report it as an internal error, with its type
        return fail(f"internal error: {type(e).__name__}: {e}", EXIT_FAILURE)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
