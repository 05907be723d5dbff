"""LAMMPS (BPM + GRANULAR packages, pip wheel) in the DEM role of a drysim coupled run.

One program started as `mpirun -np K python drysim_lammps.py [options] serve ...` (the launcher
`drysim-lammps` does this). Every rank runs LAMMPS on its part of the box; rank 0 alone speaks
the protocol (examples/python_dem/drysim_peer.py) and broadcasts each step's forces.

The model (docs/external-engines.md says what differs from dem-proc and why):

- bonds at the touching pairs of the packing, in dem-proc's bond-id order, as
  `bond_style bpm/rotational` with k_r = k_n = 2 E R1 R2 / (R1 + R2), k_s = psi k_n and no
  bending or twisting stiffness; its own break rule is off (`break no`): the adapter applies
  model.md's (tension at F_n,max, Mohr-Coulomb shear c A + F_n tan phi) to LAMMPS's bond forces
  at every check, so the mode is known;
- contacts that were never bonded: `pair_style granular`, hooke k_n, linear_history k_s,
  friction tan phi; a broken bond's pair stays excluded from the pair force (see the doc);
- frictionless walls, k = 2 E R, at the packing extents (bottom and four sides);
- `fix damping/cundall` (the local damping of dem-proc), `fix nve/bpm/sphere`;
- capillary forces through `fix external pf/array` on every rank for its own atoms;
- held particles (no intact bond): `fix freeze`, velocities zeroed, as dem-proc.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np
from mpi4py import MPI

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "examples", "python_dem"))

from drysim_peer import (  # noqa: E402
    BREAK_SHEAR,
    BREAK_TENSION,
    EXIT_CONFIG,
    EXIT_FAILURE,
    Broken,
    DemPeer,
    PeerError,
    Report,
    Setup,
    read_config,
    read_packing,
    serve_arguments,
    write_positions,
)

# Commands rank 0 broadcasts to the other ranks (with the step and an exit code).
GO_STEP, GO_STOP = 1, 2
# More radius classes than this would need as many atom types, pair and wall coefficients.
MAX_RADIUS_CLASSES = 16
# Walls stay this many mean radii outside the box LAMMPS needs (atoms must never leave it).
BOX_MARGIN_RADII = 20.0
# Largest dem.time_step_safety the adapter runs: measured stable with bonds and granular
# contacts (docs/external-engines.md); a larger one is refused rather than silently changed.
MAX_TIME_STEP_SAFETY = 0.5
# Sleep between tests of the step broadcast on ranks > 0 (MPICH would spin a core otherwise).
IDLE_POLL_S = 0.001


class Lammps:
    """The LAMMPS instance on this rank and what the adapter reads from it."""

    def __init__(self, comm, work_dir, centres, radii, dem, bonds, ref_dist):
        from lammps import lammps  # after mpi4py: the wheel finds libmpi through it

        self.comm = comm
        self.rank = comm.Get_rank()
        self.n = len(radii)
        self.dem = dem
        self.bonds = bonds  # (B, 2) particle ids, i < j, index = bond id
        self.ref_dist = ref_dist  # (B,) centre distance at bonding
        self.radii = radii
        E = dem["young_modulus"]
        classes = np.unique(radii)
        self.atom_type = np.searchsorted(classes, radii) + 1
        pair_class = [(int(a), int(b)) for a, b in zip(self.atom_type[bonds[:, 0]], self.atom_type[bonds[:, 1]])]
        type_pairs = sorted(set((min(a, b), max(a, b)) for a, b in pair_class))
        self.bond_type = np.array(
            [type_pairs.index((min(a, b), max(a, b))) + 1 for a, b in pair_class], dtype=np.int64
        )
        # Masses as dem-proc (density scaling: every particle gets the largest one's time step).
        mass = dem["density"] * 4.0 / 3.0 * math.pi * radii**3
        t_crit = np.sqrt(mass / (2.0 * E * radii))
        if dem["density_scaling"]:
            t = t_crit.max()
            mass = np.maximum(mass, t * t * 2.0 * E * radii)
        else:
            t = t_crit.min()
        density = mass / (4.0 / 3.0 * math.pi * radii**3)
        self.dt = dem["time_step_safety"] * t
        self.lo = (centres - radii[:, None]).min(axis=0)
        self.hi = (centres + radii[:, None]).max(axis=0)
        margin = BOX_MARGIN_RADII * radii.mean()
        data = os.path.join(work_dir, "lammps.data")
        if self.rank == 0:
            write_data(data, centres, radii, density, self.atom_type, len(classes), bonds,
                       self.bond_type, len(type_pairs), self.lo - margin, self.hi + margin)
        comm.Barrier()
        log = os.path.join(work_dir, "lammps.log") if self.rank == 0 else "none"
        self.lmp = lammps(cmdargs=["-log", log, "-screen", "none", "-nocite"], comm=comm)
        kn = lambda ra, rb: 2.0 * E * ra * rb / (ra + rb)
        psi = dem["stiffness_ratio"]
        mu = math.tan(math.radians(dem["friction_angle_deg"]))
        cmds = [
            "units si",
            "atom_style bpm/sphere",
            "boundary f f f",
            "newton on off",
            # Ghosts must reach every bonded partner; granular needs their velocities.
            f"comm_modify vel yes cutoff {num(4.0 * radii.max())}",
            f"read_data {data}",
            f"neighbor {num(dem['neighbour_skin'] * radii.mean())} bin",
            "special_bonds lj 0 1 1 coul 1 1 1",
            "pair_style granular",
        ]
        for a in range(1, len(classes) + 1):
            for b in range(a, len(classes) + 1):
                k = kn(classes[a - 1], classes[b - 1])
                cmds.append(
                    f"pair_coeff {a} {b} hooke {num(k)} 0 tangential linear_history "
                    f"{num(psi * k)} 0 {num(mu)} damping viscoelastic"
                )
        cmds.append("bond_style bpm/rotational break no smooth no")
        for t_id, (a, b) in enumerate(type_pairs, start=1):
            k = kn(classes[a - 1], classes[b - 1])
            # k_r k_s k_t k_b, criticals (unused with break no), no bond damping.
            cmds.append(f"bond_coeff {t_id} {num(k)} {num(psi * k)} 0 0 1 1 1 1 0 0 0 0")
        cmds += [
            "compute nb all nbond/atom",
            "variable unbonded atom c_nb==0",
            "group held empty",
            # Capillary forces plus the contact of broken bonds, set by on_force every step.
            "fix ext all external pf/callback 1 1",
        ]
        # Walls: one fix per radius class and axis (granular hooke has one stiffness).
        for c, radius in enumerate(classes, start=1):
            cmds.append(f"group class{c} type {c}")
            kw = 2.0 * E * radius
            for axis, (lo, hi) in zip("xyz", zip(self.lo, self.hi)):
                upper = "NULL" if axis == "z" else repr(float(hi))
                cmds.append(
                    f"fix wall{axis}{c} class{c} wall/gran granular hooke {num(kw)} 0 "
                    f"tangential linear_nohistory 0 0 {axis}plane {num(float(lo))} {upper}"
                )
        cmds += [
            "fix hold held freeze",
            # The resultant before damping, for xi (damping/cundall changes f after this).
            "fix resultant all store/force",
            f"fix damp all damping/cundall {num(dem['local_damping'])} {num(dem['local_damping'])}",
            "fix move all nve/bpm/sphere",
            "compute bf all bond/local dx dy dz b5 b6 b7",
            "compute bp all property/local batom1 batom2",
            "compute pf all pair/local force",
            f"timestep {num(self.dt)}",
            "thermo 0",
        ]
        self.lmp.commands_list(cmds)
        self.capillary = np.zeros((self.n, 3))
        self.kn_bond = kn(radii[bonds[:, 0]], radii[bonds[:, 1]]) if len(bonds) else np.zeros(0)
        self.loose = np.zeros((0, 2), dtype=np.int64)  # broken bonds (particle ids)
        self.lookup = np.full(self.n + 1, -1, dtype=np.int64)
        self.lmp.set_fix_external_callback("ext", Lammps.on_force, self)
        self.steps = 0
        self.setup_needed = True
        self.bond_index = {(int(a), int(b)): k for k, (a, b) in enumerate(bonds)}
        self.intact = np.ones(len(bonds), dtype=bool)
        self.class_radius = classes
        self.run(0)  # sets up every fix and compute
        self.refresh_held()

    def refresh_held(self) -> None:
        """Held = no intact bond (rattlers from the start, later every particle whose last bond
        broke): frozen, velocities zeroed, as dem-proc's held particles."""
        self.lmp.commands_list(
            ["group held clear", "group held variable unbonded", "velocity held set 0 0 0",
             "set group held omega 0 0 0"]
        )

    def set_forces(self, forces: np.ndarray) -> None:
        """Sets (replaces) the external force of every particle; forces (N, 3) by id."""
        self.capillary = np.ascontiguousarray(forces, dtype=np.float64)

    @staticmethod
    def on_force(self, _timestep, nlocal, tags, x, fext) -> None:
        """fix external's callback, every step on every rank for its own atoms: the capillary
        force, plus, for broken bonds, the contact dem-proc keeps: k_n max(0, overlap -
        overlap at bonding) along the line of centres (pair granular has no reference overlap
        and excludes bonded pairs; without this a broken pair would interpenetrate)."""
        fext[:] = self.capillary[tags - 1]
        if not len(self.loose):
            return
        L = self.lmp
        total = nlocal + L.extract_global("nghost")
        all_tags = L.numpy.extract_atom("id", nelem=total)
        pos = L.numpy.extract_atom("x", nelem=total, dim=3)
        self.lookup[:] = -1
        self.lookup[all_tags] = np.arange(total)
        for side, other in ((0, 1), (1, 0)):
            a = self.lookup[self.loose[:, side] + 1]
            b = self.lookup[self.loose[:, other] + 1]
            mine = (a >= 0) & (a < nlocal) & (b >= 0)
            if not mine.any():
                continue
            a, b, k = a[mine], b[mine], np.nonzero(mine)[0]
            d = pos[b] - pos[a]
            dist = np.sqrt(np.einsum("ij,ij->i", d, d))
            overlap = self.radii[self.loose[k, 0]] + self.radii[self.loose[k, 1]] - dist
            push = self.kn_loose[k] * np.maximum(overlap - self.overlap_loose[k], 0.0)
            np.add.at(fext, a, -d * (push / dist)[:, None])

    def run(self, n: int) -> None:
        """n steps; a full setup (neighbour and bond lists) only when something changed."""
        if self.setup_needed:
            self.lmp.command(f"run {n} pre yes post no")
            self.setup_needed = False
        else:
            self.lmp.command(f"run {n} pre no post no")
        self.steps += n

    def check(self):
        """Statistics of the current step on every rank, reduced: xi, mean resultant, mean
        interaction force, max utilisation; and the bonds that fail model.md's rule now,
        which are switched off (bond type 0) here."""
        L = self.lmp
        comm = self.comm
        nlocal = L.extract_setting("nlocal")
        tags = L.numpy.extract_atom("id")[:nlocal]
        x = L.numpy.extract_atom("x")[:nlocal]
        radius = L.numpy.extract_atom("radius")[:nlocal]
        held = (L.numpy.extract_atom("mask")[:nlocal] & self._held_bit()) != 0
        f = L.numpy.extract_fix("resultant", 1, 2)[:nlocal]
        fmag = np.sqrt(np.einsum("ij,ij->i", f, f))
        resultant_sum = float(fmag[~held].sum())
        moving = int((~held).sum())
        contact_sum, loaded = 0.0, 0
        # Bonds (each listed once, on the rank owning its first atom).
        bf = self._local("bf", 6)
        bp = self._local("bp", 2).astype(np.int64)
        max_util, failed = 0.0, []
        if len(bf):
            d, fi = bf[:, :3], bf[:, 3:6]
            dist = np.sqrt(np.einsum("ij,ij->i", d, d))
            # Force on atom I; d = x_I - x_J. Compression positive, as dem-proc.
            fn = np.einsum("ij,ij->i", fi, d) / dist
            fs_vec = fi - d * (fn / dist)[:, None]
            fs = np.sqrt(np.einsum("ij,ij->i", fs_vec, fs_vec))
            mag = np.sqrt(np.einsum("ij,ij->i", fi, fi))
            contact_sum += float(mag[mag > 0].sum())
            loaded += int((mag > 0).sum())
            ids = np.array(
                [self.bond_index[(min(a, b) - 1, max(a, b) - 1)] for a, b in bp], dtype=np.int64
            )
            tensile, cohesion = self.strength
            util = np.abs(fn) / tensile[ids]
            max_util = float(util.max())
            friction = math.tan(math.radians(self.dem["friction_angle_deg"]))
            tension = -fn >= tensile[ids]
            shear = ~tension & (fs >= cohesion[ids] + fn * friction)
            for k in np.nonzero(tension | shear)[0]:
                failed.append((int(ids[k]), BREAK_TENSION if tension[k] else BREAK_SHEAR))
        pf = self._local("pf", 1).reshape(-1)
        contact_sum += float(pf[pf > 0].sum())
        loaded += int((pf > 0).sum())
        # Walls (frictionless, k = 2 E R): recomputed from the positions for the statistics.
        kw = 2.0 * self.dem["young_modulus"] * radius
        for axis, upper in ((0, False), (0, True), (1, False), (1, True), (2, False)):
            overlap = (x[:, axis] + radius - self.hi[axis]) if upper else (self.lo[axis] - (x[:, axis] - radius))
            touch = overlap > 0
            contact_sum += float((kw * overlap)[touch].sum())
            loaded += int(touch.sum())
        sums = comm.allreduce(np.array([resultant_sum, moving, contact_sum, loaded]), op=MPI.SUM)
        max_util = comm.allreduce(max_util, op=MPI.MAX)
        failed = sorted(sum(comm.allgather(failed), []))
        mean_resultant = sums[0] / max(sums[1], 1)
        mean_contact = sums[2] / sums[3] if sums[3] > 0 else 0.0
        if mean_contact > 0:
            xi = mean_resultant / mean_contact
        else:
            xi = math.inf if mean_resultant > 0 else 0.0
        if failed:
            self._switch_off([k for k, _ in failed])
        return xi, mean_resultant, mean_contact, max_util, failed

    def _held_bit(self) -> int:
        if not hasattr(self, "held_bit"):
            groups = self.lmp.available_ids("group")
            self.held_bit = 1 << groups.index("held")
        return self.held_bit

    def _local(self, compute: str, columns: int) -> np.ndarray:
        from lammps import LMP_STYLE_LOCAL, LMP_TYPE_ARRAY, LMP_TYPE_VECTOR, LMP_SIZE_ROWS

        rows = self.lmp.extract_compute(compute, LMP_STYLE_LOCAL, LMP_SIZE_ROWS)
        if not rows:
            return np.zeros((0, columns))
        kind = LMP_TYPE_VECTOR if columns == 1 else LMP_TYPE_ARRAY
        a = self.lmp.numpy.extract_compute(compute, LMP_STYLE_LOCAL, kind)
        return np.array(a, dtype=np.float64).reshape(rows, columns)

    def _switch_off(self, bond_ids: list[int]) -> None:
        """Sets the LAMMPS bond type of these bonds to 0 on every rank holding them (newton
        bond off: both atoms' copies), re-derives the held group and zeroes the new held
        particles' velocities."""
        L = self.lmp
        nlocal = L.extract_setting("nlocal")
        tags = L.numpy.extract_atom("id")[:nlocal]
        # 2D per-atom integer arrays come as ctypes pointers (the numpy wrapper returns None).
        num_bond = L.extract_atom("num_bond")
        bond_atom = L.extract_atom("bond_atom")
        bond_type = L.extract_atom("bond_type")
        want = {(int(self.bonds[k, 0]) + 1, int(self.bonds[k, 1]) + 1) for k in bond_ids}
        for a in range(nlocal):
            for m in range(num_bond[a]):
                pair = tuple(sorted((int(tags[a]), int(bond_atom[a][m]))))
                if pair in want:
                    bond_type[a][m] = 0
        self.intact[bond_ids] = False
        loose = np.nonzero(~self.intact)[0]
        self.loose = self.bonds[loose]
        self.kn_loose = self.kn_bond[loose]
        self.overlap_loose = self.radii[self.loose[:, 0]] + self.radii[self.loose[:, 1]] - self.ref_dist[loose]
        self.setup_needed = True
        self.run(0)  # rebuilds the bond list; nbond/atom then counts intact bonds only
        self.refresh_held()

    def positions(self) -> np.ndarray:
        """Every centre (N, 3) by id, on every rank."""
        x = self.lmp.gather_atoms("x", 1, 3)
        return np.ctypeslib.as_array(x).reshape(self.n, 3).copy()


def num(value) -> str:
    """A float for a LAMMPS command: the shortest text that reads back as the same double."""
    return repr(float(value))


def write_data(path, centres, radii, density, atom_type, ntypes, bonds, bond_type, nbtypes, lo, hi):
    """A LAMMPS data file (atom style bpm/sphere) with the packing's exact doubles."""
    r = num
    with open(path, "w") as f:
        f.write("drysim packing for LAMMPS\n\n")
        f.write(f"{len(radii)} atoms\n{len(bonds)} bonds\n{ntypes} atom types\n{nbtypes} bond types\n")
        f.write(f"{max(2, int(np.bincount(bonds.reshape(-1)).max()) if len(bonds) else 2)} extra bond per atom\n")
        for k, axis in enumerate("xyz"):
            f.write(f"{r(lo[k])} {r(hi[k])} {axis}lo {axis}hi\n")
        f.write("\nAtoms # bpm/sphere\n\n")
        for i in range(len(radii)):
            f.write(f"{i + 1} {atom_type[i]} 1 {r(2.0 * radii[i])} {r(density[i])} "
                    f"{r(centres[i, 0])} {r(centres[i, 1])} {r(centres[i, 2])}\n")
        if len(bonds):
            f.write("\nBonds\n\n")
            for k, (i, j) in enumerate(bonds):
                f.write(f"{k + 1} {bond_type[k]} {i + 1} {j + 1}\n")


def touching_pairs(centres, radii, factor):
    """dem-proc's bonds: pairs i < j with |x_j - x_i| <= factor (R_i + R_j), in (i, j) order,
    with the distance computed as dem-proc does (sqrt of dx*dx + dy*dy + dz*dz)."""
    n = len(radii)
    # Grid of cells of the largest reach, so the search is linear in N.
    reach = factor * 2.0 * radii.max()
    cell = np.floor((centres - centres.min(axis=0)) / reach).astype(np.int64)
    keys = {}
    for i, c in enumerate(map(tuple, cell)):
        keys.setdefault(c, []).append(i)
    out = []
    for i in range(n):
        cx, cy, cz = cell[i]
        cand = []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    cand += keys.get((cx + dx, cy + dy, cz + dz), [])
        cand = np.array(sorted(j for j in cand if j > i), dtype=np.int64)
        if not len(cand):
            continue
        d = centres[cand] - centres[i]
        dist = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        hit = dist <= factor * (radii[i] + radii[cand])
        out += [(i, int(j), float(s)) for j, s in zip(cand[hit], dist[hit])]
    if not out:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    return np.array([(i, j) for i, j, _ in out], dtype=np.int64), np.array([s for *_, s in out])


def refuse_unsupported(cfg: dict, radii: np.ndarray) -> None:
    """Settings the adapter cannot honour end the run with exit code 3 before anything runs."""
    classes = len(np.unique(radii))
    if classes > MAX_RADIUS_CLASSES:
        raise PeerError(
            f"the packing has {classes} different radii; the adapter gives each its own atom "
            f"type (exact contact stiffnesses) and supports at most {MAX_RADIUS_CLASSES}",
            EXIT_CONFIG,
        )
    if cfg["dem"]["time_step_safety"] > MAX_TIME_STEP_SAFETY:
        raise PeerError(
            f"[dem] time_step_safety = {cfg['dem']['time_step_safety']}: at most "
            f"{MAX_TIME_STEP_SAFETY} is stable with bpm/rotational bonds and granular contacts",
            EXIT_CONFIG,
        )


def serve(args, comm) -> int:
    rank = comm.Get_rank()
    cfg = read_config(args.config)
    centres, radii = read_packing(args.packing)
    dem = cfg["dem"]
    refuse_unsupported(cfg, radii)
    t0 = time.perf_counter()
    bonds, dist = touching_pairs(centres, radii, dem["bond_detection_factor"])
    engine = Lammps(comm, args.work_dir, centres, radii, dem, bonds, dist)
    area = math.pi * np.minimum(radii[bonds[:, 0]], radii[bonds[:, 1]]) ** 2
    engine.strength = (
        dem["tensile_strength"] * dem["strength_scale"] * area,
        dem["cohesion"] * dem["strength_scale"] * area,
    )
    weakest = float(engine.strength[0].min()) if len(bonds) else math.inf
    timings = {"bonding": time.perf_counter() - t0, "relax": 0.0, "exchange": 0.0, "output": 0.0}
    peer = None
    if rank == 0:
        log(f"LAMMPS on {comm.Get_size()} ranks: {len(radii)} particles, {len(bonds)} bonds, "
            f"dt = {engine.dt:.3e} s")
        setup = Setup.from_config(cfg, centres, radii, len(bonds))
        parent = os.environ.get("DRYSIM_ORCHESTRATOR_PID")
        peer = DemPeer.connect(args.run_id, setup, int(parent) if parent else None)
    try:
        steps = relax_loop(comm, engine, peer, dem, centres, weakest, timings)
    finally:
        if peer is not None:
            peer.close()
    final = engine.positions()  # collective
    if rank == 0:
        import json

        # Final centres, for comparing engines and rank counts (not part of the protocol).
        write_positions(os.path.join(args.work_dir, "positions.csv"), final)
        with open(os.path.join(args.work_dir, "timings.json"), "w") as f:
            json.dump(timings, f, indent=2)
        log(f"run finished: {steps} steps, {engine.steps} LAMMPS steps, "
            f"{int((~engine.intact).sum())} bonds broken")
    return 0


def broadcast_step(comm, peer, n):
    """Rank 0 waits for the next forces and shares them; the others wait without spinning."""
    cmd = np.zeros(3, dtype=np.int64)  # command, coupling step, exit code
    forces = np.zeros((n, 3))
    if comm.Get_rank() == 0:
        try:
            got = peer.next_forces()
        except PeerError as e:
            cmd[:] = (GO_STOP, 0, e.code)
            comm.Ibcast(cmd, root=0).Wait()
            raise
        if got is None:
            cmd[:] = (GO_STOP, 0, 0)
        else:
            cmd[:] = (GO_STEP, got.coupling_step, 0)
            forces = got.values
        comm.Ibcast(cmd, root=0).Wait()
    else:
        request = comm.Ibcast(cmd, root=0)
        while not request.Test():
            time.sleep(IDLE_POLL_S)
        got = None
    if cmd[0] == GO_STOP:
        if cmd[2] != 0:
            raise PeerError("rank 0 stopped the run", int(cmd[2]))
        return None, None
    comm.Bcast(forces, root=0)
    return got, forces


def relax_loop(comm, engine, peer, dem, centres, weakest, timings) -> int:
    rank = comm.Get_rank()
    n = len(centres)
    tol = dem["unbalanced_force_tolerance"]
    interval = dem["check_interval"]
    force_scale_reached = 0.0
    steps = 0
    while True:
        t = time.perf_counter()
        got, forces = broadcast_step(comm, peer, n)
        timings["exchange"] += time.perf_counter() - t
        if forces is None:
            return steps
        t = time.perf_counter()
        engine.set_forces(forces * dem["force_scale"])
        iterations, converged, xi, util, broken = 0, False, math.inf, 0.0, []
        while iterations < dem["max_iterations"]:
            # Checks after the first iteration and every check_interval, as dem-proc.
            chunk = 1 if iterations == 0 else interval - (iterations % interval)
            chunk = min(chunk, dem["max_iterations"] - iterations)
            engine.run(chunk)
            iterations += chunk
            xi, mean_resultant, mean_contact, max_util, failed = engine.check()
            util = max(util, max_util)
            if failed:
                # Contact points at failure, as dem-proc reports them (collective on all ranks).
                broken += contact_points(engine, failed)
            if xi < tol or mean_resultant < tol * force_scale_reached:
                converged = True
                force_scale_reached = mean_contact
                break
        timings["relax"] += time.perf_counter() - t
        t = time.perf_counter()
        x = engine.positions() if peer_two_way(comm, peer) else None
        if rank == 0:
            if peer.two_way:
                peer.send_positions(x)
            events = [Broken(k, tuple(int(v) for v in engine.bonds[k]), mode, at)
                      for k, mode, at in broken]
            peer.send_report(
                Report(
                    iterations=iterations,
                    converged=converged,
                    unbalanced_force_ratio=xi,
                    max_bond_utilisation=util,
                    intact_bonds=int(engine.intact.sum()),
                    weakest_bond_strength_n=weakest,
                ),
                events,
            )
        timings["exchange"] += time.perf_counter() - t
        steps += 1


def peer_two_way(comm, peer) -> bool:
    """Whether positions go back (known on rank 0, shared once)."""
    if not hasattr(peer_two_way, "value"):
        peer_two_way.value = comm.bcast(peer.two_way if peer is not None else None, root=0)
    return peer_two_way.value


def contact_points(engine, failed):
    """(bond id, mode, contact point) of failed bonds, from the current positions."""
    x = engine.positions()
    out = []
    for k, mode in failed:
        i, j = (int(v) for v in engine.bonds[k])
        d = x[j] - x[i]
        dist = float(np.sqrt(d @ d))
        overlap = float(engine.radii[i] + engine.radii[j]) - dist
        at = x[i] + d / dist * (float(engine.radii[i]) - 0.5 * overlap)
        out.append((k, mode, tuple(float(v) for v in at)))
    return out


def log(message: str) -> None:
    print(f"INFO {message}", file=sys.stderr, flush=True)


def unlink_mpi_shared_memory(comm) -> None:
    """Removes the names of MPICH's shared-memory segments from /dev/shm once every rank has
    mapped them (the mappings stay valid). MPICH unlinks them only in MPI_Finalize, so a killed
    rank would otherwise leave them behind. Each rank removes those it has mapped itself: the
    segments of this job, never another job's."""
    comm.Barrier()
    try:
        with open("/proc/self/maps") as maps:
            names = {line.split()[-1] for line in maps if "/dev/shm/mpich" in line}
    except OSError:
        names = set()
    comm.Barrier()  # nobody unlinks before every rank has read its own maps
    for name in sorted(names):
        try:
            os.unlink(name)
        except FileNotFoundError:
            pass


def main(argv) -> int:
    comm = MPI.COMM_WORLD
    unlink_mpi_shared_memory(comm)
    try:
        args = serve_arguments(argv, "LAMMPS adapter for drysim (run under mpirun)")
    except SystemExit as e:
        return int(e.code or 0)
    try:
        return serve(args, comm)
    except PeerError as e:
        if comm.Get_rank() == 0:
            print(f"ERROR {e}", file=sys.stderr, flush=True)
        return e.code
    except Exception as e:
        import traceback

        traceback.print_exc(file=sys.stderr)
        print(f"ERROR rank {comm.Get_rank()}: internal error: {type(e).__name__}: {e}",
              file=sys.stderr, flush=True)
        comm.Abort(EXIT_FAILURE)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
