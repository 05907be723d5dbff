"""Tests the LAMMPS adapter's bond kernel (bond_kernel.c) bit for bit against
examples/python_dem/pair_law.py. Run with the venv's python (adapters/lammps/setup.sh):

    python check_kernel.py random N SEED
        N seeded random pairs, spread so that every branch of the law is taken (intact, broken
        in tension, broken in shear, sliding, apart, out of reach, and with the "reformed"
        contact_after_break rule a reference re-formed above and at touching), under both
        rules; exit 1 naming the first pair and quantity where C and Python differ, or a branch
        no pair took
    python check_kernel.py pairs IN.csv OUT.csv FRICTION_TAN DT RULE
        the pairs of IN.csv (written by tests/tests/external_engines.rs, which compares OUT.csv
        with dem-proc's law) under RULE (bonding-overlap or reformed): the same C-against-Python
        check, then OUT.csv with Python's results

Columns of IN.csv, one pair a row: xi(3) xj(3) vi(3) vj(3) wi(3) wj(3) ri rj kn ks reference
shear(3) intact(0/1) tensile cohesion. Columns of OUT.csv: force(3) torque_arm(3) normal_force
active(0/1) mode(0 none, 1 tension, 2 shear) shear(3) intact(0/1) reference, doubles as
shortest round-trip text. Nothing here is timed.
"""

from __future__ import annotations

import ctypes
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "examples", "python_dem"))

from pair_law import pair_step  # noqa: E402

sys.path.insert(0, HERE)
from drysim_lammps import load_kernel  # noqa: E402

VECTORS = ("xi", "xj", "vi", "vj", "wi", "wj")
SCALARS = ("ri", "rj", "kn", "ks")
RULES = ("bonding-overlap", "reformed")
# pair_law.py's modes as bond_kernel.c numbers them.
NONE, TENSION, SHEAR = 0, 1, 2


def columns(table: np.ndarray) -> dict:
    """The named inputs of a (k, 31) table."""
    out, c = {}, 0
    for name in VECTORS:
        out[name] = np.ascontiguousarray(table[:, c:c + 3])
        c += 3
    for name in SCALARS + ("reference",):
        out[name] = np.ascontiguousarray(table[:, c])
        c += 1
    out["shear"] = np.ascontiguousarray(table[:, c:c + 3])
    out["intact"] = table[:, c + 3] > 0.5
    out["tensile"] = np.ascontiguousarray(table[:, c + 4])
    out["cohesion"] = np.ascontiguousarray(table[:, c + 5])
    return out


def with_python(p: dict, friction_tan: float, dt: float, rule: str) -> dict:
    shear, intact, reference = p["shear"].copy(), p["intact"].copy(), p["reference"].copy()
    s = pair_step(*(p[n] for n in VECTORS), *(p[n] for n in SCALARS), reference, shear, intact,
                  p["tensile"], p["cohesion"], friction_tan, dt, reformed=rule == "reformed")
    mode = np.where(s.tension, TENSION, np.where(s.shear_break, SHEAR, NONE))
    return {"force": s.force, "arm": s.torque_arm, "normal_force": s.normal_force,
            "active": s.active.astype(np.int64), "mode": mode.astype(np.int64),
            "shear": shear, "intact": intact.astype(np.int64), "reference": reference}


def with_c(p: dict, friction_tan: float, dt: float, rule: str) -> dict:
    k = len(p["ri"])
    lib = load_kernel()
    dp = ctypes.POINTER(ctypes.c_double)
    ip = ctypes.POINTER(ctypes.c_int64)
    lib.drysim_pair_law_many.argtypes = (
        [ctypes.c_int64] + [dp] * 11 + [ctypes.c_int64]
        + [dp, ip, dp, dp, ctypes.c_double, ctypes.c_double] + [dp, dp, dp, ip, ip])
    lib.drysim_pair_law_many.restype = None
    shear, reference = p["shear"].copy(), p["reference"].copy()
    intact = p["intact"].astype(np.int64)
    out = {"force": np.zeros((k, 3)), "arm": np.zeros((k, 3)), "normal_force": np.zeros(k),
           "active": np.zeros(k, dtype=np.int64), "mode": np.zeros(k, dtype=np.int64)}
    d = lambda a: a.ctypes.data_as(dp)  # noqa: E731
    i = lambda a: a.ctypes.data_as(ip)  # noqa: E731
    lib.drysim_pair_law_many(
        k, *(d(p[n]) for n in VECTORS), *(d(p[n]) for n in SCALARS), d(reference),
        int(rule == "reformed"), d(shear), i(intact), d(p["tensile"]), d(p["cohesion"]),
        friction_tan, dt, d(out["force"]), d(out["arm"]), d(out["normal_force"]),
        i(out["active"]), i(out["mode"]))
    out["shear"], out["intact"], out["reference"] = shear, intact, reference
    return out


def compare(py: dict, c: dict) -> None:
    """Exits 1 at the first pair whose results differ in any bit."""
    for name, a in py.items():
        b = c[name]
        same = a.view(np.int64) == b.view(np.int64) if a.dtype == np.float64 else a == b
        if same.ndim > 1:
            same = same.all(axis=1)
        if not same.all():
            k = int(np.flatnonzero(~same)[0])
            sys.exit(f"bond kernel and pair_law.py differ: pair {k}, {name}: C {b[k]!r}, "
                     f"Python {a[k]!r}")


def random_pairs(n: int, seed: int) -> tuple[np.ndarray, float, float]:
    """n pairs around contact, spread over the law's branches; (table, tan(phi), dt)."""
    rng = np.random.default_rng(seed)
    young = 30e9
    ri, rj = rng.uniform(0.1e-3, 0.3e-3, n), rng.uniform(0.1e-3, 0.3e-3, n)
    xi = rng.uniform(-1e-3, 1e-3, (n, 3))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    reference = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.0, 2e-9, n))
    # Centre distances from 1e-8 m closer to 1e-8 m farther than the bonding distance.
    gap = rng.uniform(-1e-8, 1e-8, n)
    xj = xi + direction * (ri + rj - reference + gap)[:, None]
    kn = 2.0 * young * ri * rj / (ri + rj)
    ks = 0.2 * kn
    shear = rng.normal(size=(n, 3)) * (kn * 10.0 ** rng.uniform(-12, -8, n))[:, None]
    v = lambda scale: rng.normal(size=(n, 3)) * scale  # noqa: E731
    area = np.pi * np.minimum(ri, rj) ** 2
    strength = 10.0 ** rng.uniform(-3, 1, n)
    intact = rng.random(n) < 0.7
    table = np.column_stack([xi, xj, v(1e-3), v(1e-3), v(10.0), v(10.0), ri, rj, kn, ks,
                             reference, shear, intact, 4e6 * area * strength,
                             40e6 * area * strength])
    return table, np.tan(np.radians(30.0)), 7.6e-8


def branches(table: np.ndarray, py: dict, rule: str) -> None:
    """Exits 1 if a branch of the law was taken by no pair (the check would prove little)."""
    p = columns(table)
    moved = py["reference"] != p["reference"]
    taken = {
        "intact": (py["intact"] == 1).any(),
        "broken in tension": (py["mode"] == TENSION).any(),
        "broken in shear": (py["mode"] == SHEAR).any(),
        "sliding": ((p["intact"] == 0) & (py["active"] == 1)
                    & (np.linalg.norm(py["shear"], axis=1) > 0)).any(),
        "apart or out of reach": (py["active"] == 0).any(),
    }
    if rule == "reformed":
        taken["reference re-formed above touching"] = (moved & (py["reference"] > 0)).any()
        taken["reference re-formed at touching"] = (moved & (py["reference"] == 0)).any()
    elif moved.any():
        sys.exit(f"{rule}: a reference moved (pair {int(np.flatnonzero(moved)[0])})")
    missing = [name for name, hit in taken.items() if not hit]
    if missing:
        sys.exit(f"no random pair took: {', '.join(missing)}")


def text(a) -> str:
    return repr(float(a)) if isinstance(a, (float, np.floating)) else str(int(a))


def main(argv) -> int:
    if len(argv) == 3 and argv[0] == "random":
        table, friction_tan, dt = random_pairs(int(argv[1]), int(argv[2]))
        p = columns(table)
        for rule in RULES:
            py = with_python(p, friction_tan, dt, rule)
            compare(py, with_c(p, friction_tan, dt, rule))
            branches(table, py, rule)
        print(f"bond kernel = pair_law.py on {len(table)} random pairs, both rules")
        return 0
    if len(argv) == 6 and argv[0] == "pairs" and argv[5] in RULES:
        table = np.loadtxt(argv[1], delimiter=",", ndmin=2)
        friction_tan, dt, rule = float(argv[3]), float(argv[4]), argv[5]
        p = columns(table)
        py = with_python(p, friction_tan, dt, rule)
        compare(py, with_c(p, friction_tan, dt, rule))
        with open(argv[2], "w") as f:
            for k in range(len(table)):
                row = [*py["force"][k], *py["arm"][k], py["normal_force"][k], py["active"][k],
                       py["mode"][k], *py["shear"][k], py["intact"][k], py["reference"][k]]
                f.write(",".join(text(x) for x in row) + "\n")
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
