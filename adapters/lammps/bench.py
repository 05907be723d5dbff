"""Relaxation cost of the LAMMPS adapter against dem-proc on the same aggregate and load.

    python bench.py prepare DIR --packing P.csv [--tile NX NY NZ] [--seed S]
        writes DIR/packing.csv (P tiled NX x NY x NZ times, copies one packing width apart)
        and DIR/forces.bin (3N little-endian f64: a seeded random force of order 1e-4 N per
        particle, the order of the thesis' capillary forces)
    mpirun -np K python bench.py run DIR --iterations N
        relaxes that aggregate under those forces for exactly N iterations with the adapter's
        relaxation (drysim_lammps.relax with a tolerance nothing reaches: checks after the
        first iteration and every check_interval) and prints one JSON line: wall and CPU
        seconds (CPU summed over the ranks), per iteration and per bond-iteration

`cargo run --release -p benchmarks --bin engines DIR N` does the same with dem-proc. The numbers
go to docs/performance.md; nothing here asserts a speed.
"""

import argparse
import json
import os
import resource
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "..", "examples", "python_dem"))

TEST_FORCE_N = 1e-4


def prepare(args):
    from drysim_peer import read_packing

    x, r = read_packing(args.packing)
    width = (x + r[:, None]).max(axis=0) - (x - r[:, None]).min(axis=0)
    parts_x, parts_r = [], []
    for i in range(args.tile[0]):
        for j in range(args.tile[1]):
            for k in range(args.tile[2]):
                parts_x.append(x + width * np.array([i, j, k]))
                parts_r.append(r)
    x, r = np.concatenate(parts_x), np.concatenate(parts_r)
    os.makedirs(args.dir, exist_ok=True)
    with open(os.path.join(args.dir, "packing.csv"), "w") as f:
        f.write("id,x,y,z,radius\n")
        for i, (p, q) in enumerate(zip(x.tolist(), r.tolist())):
            f.write(f"{i},{p[0]!r},{p[1]!r},{p[2]!r},{q!r}\n")
    rng = np.random.default_rng(args.seed)
    forces = rng.uniform(-TEST_FORCE_N, TEST_FORCE_N, size=(len(r), 3))
    forces.astype("<f8").tofile(os.path.join(args.dir, "forces.bin"))
    print(f"{len(r)} spheres in {args.dir}")


def run(args):
    from mpi4py import MPI
    import drysim_lammps as A
    from drysim_peer import DEM_DEFAULTS, read_packing

    comm = MPI.COMM_WORLD
    x, r = read_packing(os.path.join(args.dir, "packing.csv"))
    forces = np.fromfile(os.path.join(args.dir, "forces.bin"), dtype="<f8").reshape(-1, 3)
    dem = dict(DEM_DEFAULTS)
    bonds, dist = A.touching_pairs(x, r, dem["bond_detection_factor"])
    engine = A.Lammps(comm, args.dir, x, r, dem, bonds, dist, A.bond_strengths(r, bonds, dem))
    # The adapter's relaxation with a tolerance nothing reaches: exactly N iterations (checks
    # after the first and every check_interval, as in a coupled run).
    dem["unbalanced_force_tolerance"] = 0.0
    dem["max_iterations"] = args.iterations
    comm.Barrier()
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    engine.set_forces(forces)
    done = A.relax(engine, dem, 0.0)[0]
    comm.Barrier()
    wall = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    cpu = comm.allreduce(cpu)
    if comm.Get_rank() == 0:
        print(json.dumps({
            "engine": f"lammps np {comm.Get_size()}", "spheres": len(r), "bonds": len(bonds),
            "iterations": done, "wall_s": wall, "cpu_s": cpu,
            "wall_us_per_iteration": 1e6 * wall / done,
            "wall_ns_per_bond_iteration": 1e9 * wall / done / max(len(bonds), 1),
            "cpu_ns_per_bond_iteration": 1e9 * cpu / done / max(len(bonds), 1),
        }))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("prepare")
    a.add_argument("dir")
    a.add_argument("--packing", required=True)
    a.add_argument("--tile", type=int, nargs=3, default=[1, 1, 1])
    a.add_argument("--seed", type=int, default=1)
    b = sub.add_parser("run")
    b.add_argument("dir")
    b.add_argument("--iterations", type=int, default=2000)
    args = p.parse_args()
    prepare(args) if args.cmd == "prepare" else run(args)


if __name__ == "__main__":
    main()
