"""LAMMPS (GRANULAR package, pip wheel) in the DEM role of a drysim coupled run.

One program started as `mpirun -np K python drysim_lammps.py [options] serve ...` (the launcher
`drysim-lammps` does this). Every rank runs LAMMPS on its part of the box; rank 0 alone speaks
the protocol (examples/python_dem/drysim_peer.py) and broadcasts each step's forces.

The model is dem-proc's (model.md section 7), step for step; docs/external-engines.md says
where it still differs and why:

- bonds at the touching pairs of the packing, in dem-proc's bond-id order, with dem-proc's pair
  law (examples/python_dem/pair_law.py: linear normal spring with tension, incremental shear,
  tension cut-off and Mohr-Coulomb failure checked every step, a broken bond a frictional contact
  from its bonding distance), applied by bond_kernel.c in `fix external`'s callback on every rank
  for its own atoms, with forces and torques; `bond_style zero` keeps the topology in LAMMPS;
- contacts of pairs that were never bonded: `pair_style granular`, hooke k_n, linear_history
  k_s, friction tan phi (the same law, other roundings);
- frictionless walls, k = 2 E R, at the packing extents (bottom and four sides), the capillary
  forces, Cundall local damping and dem-proc's symplectic Euler kick (v += F_damped dt / m, with
  dem-proc's density-scaled masses) in the same callback; `fix nve/sphere` only moves;
- held particles (no intact bond): no force, velocities zeroed, as dem-proc.

Every sum over a particle's forces is taken in dem-proc's order and the statistics of xi with
math.fsum, so 1 and K ranks give the same bits while no particle touches more than two pairs
that were never bonded (docs/external-engines.md, "Rank counts").
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import time

import numpy as np
from mpi4py import MPI

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "examples", "python_dem"))

from drysim_peer import (  # noqa: E402
    EXIT_CONFIG,
    EXIT_FAILURE,
    DemPeer,
    PeerError,
    Setup,
    read_config,
    read_packing,
    relax_ramped,
    relaxation_converged,
    serve_arguments,
    write_run_files,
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
# The bond kernel compiled by setup.sh into the venv's lib directory.
KERNEL_LIBRARY = "drysim_bond_kernel.so"
# Per atom and bond slot in LAMMPS's d2_bond array: shear force x, y, z, 1.0 if intact, and
# the overlap at which the pair's normal force is zero (the bonding overlap, until the
# "reformed" contact_after_break rule re-forms it).
BOND_STATE = 5
INTACT = 3
REFERENCE = 4


class Lammps:
    """The LAMMPS instance on this rank, and the bond law the adapter applies inside it.

    LAMMPS moves the spheres (`fix nve/sphere`, whose half kicks add nothing: the callback has
    already kicked and zeroed the forces), finds and computes the contacts of pairs that were
    never bonded (`pair_style granular`), decomposes the box over the ranks and moves atoms and
    ghosts between them. Bonds, walls, capillary forces, damping and the kick follow model.md
    section 7 through bond_kernel.c, evaluated as `fix external`'s callback on every rank for
    its own atoms (bond_style zero keeps the bond topology, so bonded pairs stay out of the pair
    force). docs/external-engines.md says why `bond_style bpm/rotational` is not used."""

    def __init__(self, comm, work_dir, centres, radii, dem, bonds, ref_dist, strength):
        from lammps import lammps  # after mpi4py: the wheel finds libmpi through it

        self.comm = comm
        self.rank = comm.Get_rank()
        self.n = len(radii)
        self.dem = dem
        self.radii = radii
        self.bonds = bonds  # (B, 2) particle ids, i < j, index = bond id
        E = dem["young_modulus"]
        psi = dem["stiffness_ratio"]
        self.friction = math.tan(math.radians(dem["friction_angle_deg"]))
        classes = np.unique(radii)
        atom_type = np.searchsorted(classes, radii) + 1
        # Masses, inertias and time step as dem-proc's Particles::set_masses, operation for
        # operation (density scaling: every particle gets the largest one's time step).
        mass = dem["density"] * 4.0 / 3.0 * math.pi * (radii * radii * radii)
        t_crit = np.sqrt(mass / (2.0 * E * radii))
        if dem["density_scaling"]:
            t = float(t_crit.max())
            mass = np.maximum(mass, t * t * (2.0 * E * radii))
        else:
            t = float(t_crit.min())
        self.inv_mass = 1.0 / mass
        self.inv_inertia = 1.0 / (0.4 * mass * radii * radii)
        density = mass / (4.0 / 3.0 * math.pi * radii**3)
        self.dt = dem["time_step_safety"] * t
        self.lo = (centres - radii[:, None]).min(axis=0)
        self.hi = (centres + radii[:, None]).max(axis=0)
        # Per bond: stiffnesses, overlap at bonding, strengths (F_n,max, c A).
        ri, rj = radii[bonds[:, 0]], radii[bonds[:, 1]]
        self.kn = 2.0 * E * ri * rj / (ri + rj)
        self.ks = psi * self.kn
        self.reference = ri + rj - ref_dist
        self.tensile, self.cohesion = strength
        self.intact = np.ones(len(bonds), dtype=bool)  # all ranks' breaks, reduced at each check
        # Each particle's bonds in bond-id order, one slot each: slot_bond[p, s] is the bond id
        # (-1 for none), slot_other[p, s] the particle at its other end.
        count = np.bincount(bonds.reshape(-1), minlength=self.n) if len(bonds) else np.zeros(self.n, int)
        self.slots = max(1, int(count.max()) if self.n else 1)
        self.slot_bond = np.full((self.n, self.slots), -1, dtype=np.int64)
        self.slot_other = np.zeros((self.n, self.slots), dtype=np.int64)
        fill = np.zeros(self.n, dtype=np.int64)
        for b, (i, j) in enumerate(bonds.tolist()):
            for p, q in ((i, j), (j, i)):
                self.slot_bond[p, fill[p]] = b
                self.slot_other[p, fill[p]] = q
                fill[p] += 1
        margin = BOX_MARGIN_RADII * radii.mean()
        data = os.path.join(work_dir, "lammps.data")
        if self.rank == 0:
            write_data(data, centres, radii, density, atom_type, len(classes), bonds,
                       self.lo - margin, self.hi + margin)
        comm.Barrier()
        log = os.path.join(work_dir, "lammps.log") if self.rank == 0 else "none"
        self.lmp = lammps(cmdargs=["-log", log, "-screen", "none", "-nocite"], comm=comm)
        cmds = [
            "units si",
            "atom_style bpm/sphere",
            "boundary f f f",
            "newton on off",
            # Ghosts must reach every bonded partner, with velocities and angular velocities
            # (the shear increment of a bond and of a granular contact needs them).
            f"comm_modify vel yes cutoff {num(4.0 * radii.max())}",
            f"read_data {data}",
            f"neighbor {num(dem['neighbour_skin'] * radii.mean())} bin",
            # Bonded pairs (intact or broken) stay out of the pair force: the bond law has them.
            "special_bonds lj 0 1 1 coul 1 1 1",
            "pair_style granular",
        ]
        for a in range(1, len(classes) + 1):
            for b in range(a, len(classes) + 1):
                k = 2.0 * E * classes[a - 1] * classes[b - 1] / (classes[a - 1] + classes[b - 1])
                cmds.append(
                    f"pair_coeff {a} {b} hooke {num(k)} 0 tangential linear_history "
                    f"{num(psi * k)} 0 {num(self.friction)} damping viscoelastic"
                )
        cmds += ["bond_style zero", "bond_coeff *"]
        cmds += [
            # Per atom and slot: the bond's shear force (3), whether it is intact (1) and its
            # zero-force overlap (1). LAMMPS carries these with the atom to another rank.
            f"fix bondstate all property/atom d2_bond {BOND_STATE * self.slots}",
            # Its callback sees the forces of the pairs never bonded, adds bonds, capillary
            # forces and walls, damps and kicks (bond_kernel.c); no fix may follow it that
            # changes forces or velocities. nve/sphere then only moves.
            "fix ext all external pf/callback 1 1",
            "fix move all nve/sphere",
            "compute pf all pair/local force p4",
            f"timestep {num(self.dt)}",
            "thermo 0",
        ]
        self.lmp.commands_list(cmds)
        self._init_state()
        self.kernel = Kernel(self, bonds, dem)
        self.steps = 0
        self.lmp.command("run 0 pre yes post no")  # sets up every fix and compute
        self.kernel.raise_if_missing()

    def _init_state(self) -> None:
        """Every bond intact, no shear force, its overlap at bonding, on the atoms of this
        rank."""
        L = self.lmp
        nlocal = L.extract_setting("nlocal")
        ids = L.numpy.extract_atom("id")[:nlocal] - 1
        state = L.numpy.extract_atom("d2_bond").reshape(nlocal, self.slots, BOND_STATE)
        state[:] = 0.0
        slots = self.slot_bond[ids]
        state[:, :, INTACT] = (slots >= 0).astype(np.float64)
        state[:, :, REFERENCE] = np.where(slots >= 0, self.reference[np.maximum(slots, 0)], 0.0)

    def set_forces(self, forces: np.ndarray) -> None:
        """Sets (replaces) the external force of every particle, forces (N, 3) by id, from the
        next move on, and records the resultants of the current positions under it (the first
        check of a relaxation, as dem-proc's first iteration evaluates the current positions)."""
        self.kernel.capillary[:] = forces
        self.kernel.reload(stats=True)

    def run(self, n: int, check: bool = False) -> None:
        """n steps (each: move, then evaluate the forces of the new positions); with `check`,
        the last evaluation records the statistics of xi."""
        self.kernel.struct.check_at = self.steps + n if check else -1
        self.lmp.command(f"run {n} pre no post no")
        self.steps += n
        self.kernel.raise_if_missing()

    def check(self):
        """After `run(n, check=True)`: xi, mean resultant, mean interaction force and max
        utilisation of the last step, and the bonds broken since the last check (every
        rank's, in the order they failed: step, then bond id), on every rank. The sums are
        math.fsum over all ranks' terms, so they do not depend on the rank count."""
        k = self.kernel
        pf = self._pair_forces()
        mine = (k.resultants(), np.concatenate([k.interactions(), pf[pf > 0]]),
                k.struct.max_utilisation, k.take_breaks())
        parts = self.comm.allgather(mine)
        resultant = math.fsum(np.concatenate([p[0] for p in parts]))
        moving = sum(len(p[0]) for p in parts)
        forces = np.concatenate([p[1] for p in parts])
        contact = math.fsum(forces)
        max_util = max(p[2] for p in parts)
        failed = sorted(b for p in parts for b in p[3])
        for _, bond, _, _ in failed:
            self.intact[bond] = False
        mean_resultant = resultant / max(moving, 1)
        mean_contact = contact / len(forces) if len(forces) else 0.0
        if mean_contact > 0:
            xi = mean_resultant / mean_contact
        else:
            xi = math.inf if mean_resultant > 0 else 0.0
        broken = [(bond, mode, at) for _, bond, mode, at in failed]
        return xi, mean_resultant, mean_contact, max_util, broken

    def _pair_forces(self) -> np.ndarray:
        """|F| of this rank's granular contacts now: sqrt(F_n^2 + |F_s|^2) from compute
        pair/local (its `force` is the normal force alone, p4 the shear force magnitude)."""
        from lammps import LMP_SIZE_ROWS, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY

        rows = self.lmp.extract_compute("pf", LMP_STYLE_LOCAL, LMP_SIZE_ROWS)
        if not rows:
            return np.zeros(0)
        a = np.array(self.lmp.numpy.extract_compute("pf", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY),
                     dtype=np.float64).reshape(rows, 2)
        return np.sqrt(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1])

    def positions(self) -> np.ndarray:
        """Every centre (N, 3) by id, on every rank."""
        x = self.lmp.gather_atoms("x", 1, 3)
        return np.ctypeslib.as_array(x).reshape(self.n, 3).copy()

class KernelStruct(ctypes.Structure):
    """`struct kernel` of bond_kernel.c, field for field."""

    _fields_ = [
        ("lammps", ctypes.c_void_p),
        ("extract_atom", ctypes.c_void_p),
        ("extract_global", ctypes.c_void_p),
        ("particles", ctypes.c_int64),
        ("bonds", ctypes.c_int64),
        ("slots", ctypes.c_int64),
        ("reformed", ctypes.c_int64),
    ] + [(name, ctypes.c_void_p) for name in (
        "bond_i", "bond_j", "kn", "ks", "tensile", "cohesion", "radius",
        "inv_mass", "inv_inertia", "slot_bond", "slot_other")] + [
        ("friction_tan", ctypes.c_double),
        ("dt", ctypes.c_double),
        ("young_modulus", ctypes.c_double),
        ("damping", ctypes.c_double),
        ("lo", ctypes.c_double * 3),
        ("hi", ctypes.c_double * 3),
    ] + [(name, ctypes.c_void_p) for name in (
        "capillary", "lookup", "bond_force", "bond_torque", "velocity", "spin", "base_force",
        "base_torque", "held")] + [
        ("last_step", ctypes.c_int64),
        ("check_at", ctypes.c_int64),
        ("missing", ctypes.c_int64),
        ("repeated", ctypes.c_int64),
        ("breaks", ctypes.c_int64),
        ("break_capacity", ctypes.c_int64),
    ] + [(name, ctypes.c_void_p) for name in (
        "break_step", "break_bond", "break_mode", "break_at")] + [
        ("n_resultant", ctypes.c_int64),
        ("n_interaction", ctypes.c_int64),
        ("resultant", ctypes.c_void_p),
        ("interaction", ctypes.c_void_p),
        ("max_utilisation", ctypes.c_double),
    ]


def load_kernel() -> ctypes.CDLL:
    """The compiled bond kernel of this venv (setup.sh builds it from bond_kernel.c)."""
    path = os.path.join(sys.prefix, "lib", KERNEL_LIBRARY)
    try:
        return ctypes.CDLL(path)
    except OSError as e:
        raise PeerError(f"cannot load {path} ({e}): run adapters/lammps/setup.sh", EXIT_CONFIG) from e


class Kernel:
    """The bond kernel of one rank: its struct, the arrays it points to (kept alive here) and
    its registration as fix external's callback."""

    def __init__(self, engine: "Lammps", bonds: np.ndarray, dem: dict):
        L = engine.lmp
        if L.extract_setting("tagint") != 4 or L.extract_setting("bigint") != 8:
            raise PeerError("the LAMMPS library is not built with 32-bit tagint and 64-bit "
                            "bigint (LAMMPS_SMALLBIG), which bond_kernel.c assumes", EXIT_CONFIG)
        self.lib = load_kernel()
        n, b = engine.n, len(bonds)
        keep = lambda a, dtype: np.ascontiguousarray(a, dtype=dtype)
        self.arrays = {
            "bond_i": keep(bonds[:, 0], np.int64), "bond_j": keep(bonds[:, 1], np.int64),
            "kn": keep(engine.kn, np.float64), "ks": keep(engine.ks, np.float64),
            "tensile": keep(engine.tensile, np.float64),
            "cohesion": keep(engine.cohesion, np.float64),
            "radius": keep(engine.radii, np.float64),
            "inv_mass": keep(engine.inv_mass, np.float64),
            "inv_inertia": keep(engine.inv_inertia, np.float64),
            "slot_bond": keep(engine.slot_bond, np.int64),
            "slot_other": keep(engine.slot_other, np.int64),
            "capillary": np.zeros((n, 3)),
            "lookup": np.full(n, -1, dtype=np.int64),
            "bond_force": np.zeros((n, engine.slots, 3)), "bond_torque": np.zeros((n, 3)),
            "velocity": np.zeros((n, 3)), "spin": np.zeros((n, 3)),
            "base_force": np.zeros((n, 3)), "base_torque": np.zeros((n, 3)),
            "held": keep(engine.slot_bond[:, 0] < 0, np.uint8),
            "break_step": np.zeros(max(b, 1), dtype=np.int64),
            "break_bond": np.zeros(max(b, 1), dtype=np.int64),
            "break_mode": np.zeros(max(b, 1), dtype=np.int64),
            "break_at": np.zeros((max(b, 1), 3)),
            "resultant": np.zeros(max(n, 1)),
            "interaction": np.zeros(max(2 * b + 5 * n, 1)),
        }
        self.capillary = self.arrays["capillary"]
        s = KernelStruct()
        s.lammps = L.lmp
        s.extract_atom = ctypes.cast(L.lib.lammps_extract_atom, ctypes.c_void_p).value
        s.extract_global = ctypes.cast(L.lib.lammps_extract_global, ctypes.c_void_p).value
        s.particles, s.bonds, s.slots = n, b, engine.slots
        s.reformed = int(dem["contact_after_break"] == "reformed")
        for name, array in self.arrays.items():
            setattr(s, name, array.ctypes.data)
        s.friction_tan = engine.friction
        s.dt = engine.dt
        s.young_modulus = dem["young_modulus"]
        s.damping = dem["local_damping"]
        s.lo[:] = [float(v) for v in engine.lo]
        s.hi[:] = [float(v) for v in engine.hi]
        # The evaluation of `run 0` (the packing at rest) is the first check's.
        s.last_step, s.check_at, s.break_capacity = -1, 0, b
        self.struct = s
        register = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p,
                                    ctypes.c_void_p)(("lammps_set_fix_external_callback", L.lib))
        callback = ctypes.cast(self.lib.drysim_on_force, ctypes.c_void_p).value
        register(L.lmp, b"ext", callback, ctypes.addressof(s))
        self.lib.drysim_reload.argtypes = [ctypes.c_void_p, ctypes.c_int]
        self.lib.drysim_reload.restype = None

    def reload(self, stats: bool) -> None:
        """The new capillary forces into the forces of the last evaluation (bond_kernel.c)."""
        self.lib.drysim_reload(ctypes.addressof(self.struct), 1 if stats else 0)

    def raise_if_missing(self) -> None:
        if self.struct.missing:
            raise PeerError(f"{self.struct.missing} bond evaluations found their partner atom "
                            "on no rank's ghost shell (comm cutoff too short)", EXIT_FAILURE)
        if self.struct.repeated:
            raise PeerError("LAMMPS evaluated the forces of a step twice (a `run` with setup); "
                            "the bond law would count its shear increment twice", EXIT_FAILURE)

    def resultants(self) -> np.ndarray:
        return self.arrays["resultant"][: self.struct.n_resultant].copy()

    def interactions(self) -> np.ndarray:
        return self.arrays["interaction"][: self.struct.n_interaction].copy()

    def take_breaks(self) -> list:
        """(step, bond id, mode, contact point) of the breaks since the last call."""
        a, count = self.arrays, self.struct.breaks
        out = [(int(a["break_step"][e]), int(a["break_bond"][e]), int(a["break_mode"][e]),
                tuple(float(c) for c in a["break_at"][e])) for e in range(count)]
        self.struct.breaks = 0
        return out


def num(value) -> str:
    """A float for a LAMMPS command: the shortest text that reads back as the same double."""
    return repr(float(value))


def write_data(path, centres, radii, density, atom_type, ntypes, bonds, lo, hi):
    """A LAMMPS data file (atom style bpm/sphere, one bond type) with the packing's exact
    doubles."""
    r = num
    with open(path, "w") as f:
        f.write("drysim packing for LAMMPS\n\n")
        f.write(f"{len(radii)} atoms\n{len(bonds)} bonds\n{ntypes} atom types\n1 bond types\n")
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
                f.write(f"{k + 1} 1 {i + 1} {j + 1}\n")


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
            f"{MAX_TIME_STEP_SAFETY} is tested with bonds and granular contacts",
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
    strength = bond_strengths(radii, bonds, dem)
    engine = Lammps(comm, args.work_dir, centres, radii, dem, bonds, dist, strength)
    weakest = float(strength[0].min()) if len(bonds) else math.inf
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
        write_run_files(args.work_dir, final, timings)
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


def bond_strengths(radii, bonds, dem):
    """F_n,max = sigma_t A and c A per bond, A = pi min(R)^2, times strength_scale."""
    area = math.pi * np.minimum(radii[bonds[:, 0]], radii[bonds[:, 1]]) ** 2
    scale = dem["strength_scale"]
    return dem["tensile_strength"] * scale * area, dem["cohesion"] * scale * area


def relax(engine, dem, force_scale_reached: float):
    """dem-proc's relaxation: iterations until, at a check (after the first iteration and every
    check_interval), dem-proc's stopping rule holds (drysim_peer.relaxation_converged: xi < tol,
    or the mean unbalanced force < tol x the force scale of the last equilibrium unless
    `follow_cascades` and a bond broke), or max_iterations. Collective. Returns (iterations, converged, xi, max
    utilisation, broken [(bond id, mode, contact point)], force scale).

    An iteration of dem-proc evaluates the forces of the current positions, then moves; a LAMMPS
    step moves, then evaluates. So iteration m's check reads the evaluation of LAMMPS step
    (start + m - 1), the first one that of the last step before this call (with the new load
    put in by set_forces), and the relaxation ends with one more step: the last move, whose
    evaluation (and the breaks in it) belongs to the next call, as in dem-proc."""
    interval = dem["check_interval"]
    limit = dem["max_iterations"]
    iterations, converged, xi, util, broken = 0, False, math.inf, 0.0, []
    evaluated = 1  # the evaluation of the current positions
    while iterations < limit:
        target = 1 if iterations == 0 else min(limit, (iterations // interval + 1) * interval)
        if target > evaluated:
            engine.run(target - evaluated, check=True)
            evaluated = target
        iterations = target
        xi, mean_resultant, mean_contact, max_util, failed = engine.check()
        util = max(util, max_util)
        broken += failed
        if relaxation_converged(xi, mean_resultant, dem, force_scale_reached, bool(broken)):
            converged = True
            force_scale_reached = mean_contact
            break
    engine.run(1, check=True)
    return iterations, converged, xi, util, broken, force_scale_reached


def relax_loop(comm, engine, peer, dem, centres, weakest, timings) -> int:
    rank = comm.Get_rank()
    n = len(centres)
    force_scale_reached = 0.0
    steps = 0
    while True:
        t = time.perf_counter()
        got, forces = broadcast_step(comm, peer, n)
        timings["exchange"] += time.perf_counter() - t
        if forces is None:
            return steps
        t = time.perf_counter()
        # The first load is ramped from zero, as dem-proc does ([dem] first_load_increments).
        increments = dem["first_load_increments"] if steps == 0 else 1

        def relax_once():
            nonlocal force_scale_reached
            *outcome, force_scale_reached = relax(engine, dem, force_scale_reached)
            return outcome

        outcome = relax_ramped(
            forces, increments, lambda f: engine.set_forces(f * dem["force_scale"]), relax_once
        )
        timings["relax"] += time.perf_counter() - t
        t = time.perf_counter()
        x = engine.positions() if peer_two_way(comm, peer) else None
        if rank == 0:
            if peer.two_way:
                peer.send_positions(x)
            peer.send_relaxation(outcome, engine.bonds, int(engine.intact.sum()), weakest)
        timings["exchange"] += time.perf_counter() - t
        steps += 1


def peer_two_way(comm, peer) -> bool:
    """Whether positions go back (known on rank 0, shared once)."""
    if not hasattr(peer_two_way, "value"):
        peer_two_way.value = comm.bcast(peer.two_way if peer is not None else None, root=0)
    return peer_two_way.value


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
