#!/usr/bin/env python3
"""Runs one case of the issue-18 damage sweep again with another DEM, like for like, and
compares the broken bonds of two results directories (docs/yade-reference.md).

    reference.py run CASE_DIR OUT_DIR [--engine yade|dem-proc] [--set dem.KEY=VALUE ...]
                 [--orchestrator PATH] [-- ADAPTER_OPTIONS...]
    reference.py compare DIR_A DIR_B       # one JSON line: broken A / B, Jaccard, modes, S
    reference.py table SWEEP_DIR OUT_DIR   # the Markdown tables of docs/yade-reference.md

CASE_DIR is a sweep case (`<sweep>/<config>/<variant>/seed-<s>/strength-<x>`): its config.toml
is taken as it is (same packing, network, drying, [dem] parameters and coupling interval), with
`[run] packing` made absolute and, for `--engine yade`, `[processes.dem]` pointed at
run-yade.sh with ADAPTER_OPTIONS. pnm-proc computes the same forces for either DEM (one-way).
Plain Python 3.11 (tomllib); writes the config TOML itself (flat tables of scalars and lists).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tomllib

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_ORCHESTRATOR = os.path.join(HERE, "..", "..", "target", "release", "orchestrator")
# [coupling] step_timeout_s of the re-runs (s); see run().
STEP_TIMEOUT_S = 600.0


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def write_toml(path: str, cfg: dict) -> None:
    lines = []

    def table(name, body):
        scalars = {k: v for k, v in body.items() if not isinstance(v, dict)}
        lines.append(f"[{name}]")
        lines.extend(f"{k} = {toml_value(v)}" for k, v in scalars.items())
        lines.append("")
        for k, v in body.items():
            if isinstance(v, dict):
                table(f"{name}.{k}", v)

    for name, body in cfg.items():
        table(name, body)
    with open(path, "w") as f:
        f.write("\n".join(lines))


def parse_set(items):
    out = []
    for item in items:
        key, _, value = item.partition("=")
        section, _, name = key.partition(".")
        out.append((section, name, tomllib.loads(f"v = {value}")["v"]))
    return out


def run(args, adapter_options) -> int:
    case = os.path.abspath(args.case)
    with open(os.path.join(case, "config.toml"), "rb") as f:
        cfg = tomllib.load(f)
    packing = cfg["run"]["packing"]
    cfg["run"]["packing"] = os.path.normpath(os.path.join(case, packing))
    # Not physics: Yade's ramped first step takes minutes of wall time on a loaded machine, and
    # pnm-proc gives up after 4 x step_timeout_s without a command.
    cfg["coupling"]["step_timeout_s"] = max(cfg["coupling"].get("step_timeout_s", 60.0), STEP_TIMEOUT_S)
    for section, name, value in parse_set(args.set or []):
        cfg[section][name] = value
    if args.engine == "yade":
        cfg["processes"]["dem"] = {
            "program": os.path.join(HERE, "run-yade.sh"),
            "args": list(adapter_options),
        }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    config_path = os.path.abspath(args.out) + ".toml"
    write_toml(config_path, cfg)
    cmd = [args.orchestrator, "run", config_path, "--out", args.out]
    print(" ".join(cmd), file=sys.stderr, flush=True)
    return subprocess.call(cmd)


def broken_pairs(results: str) -> dict:
    """(a, b) -> (mode, coupling_step) of every broken bond in results/bonds.csv."""
    with open(os.path.join(results, "bonds.csv")) as f:
        return {
            (int(r["particle_a"]), int(r["particle_b"])): (r["mode"], int(r["coupling_step"]))
            for r in csv.DictReader(f)
        }


def compare(a: str, b: str) -> dict:
    pa, pb = broken_pairs(a), broken_pairs(b)
    da = json.load(open(os.path.join(a, "damage.json")))
    db = json.load(open(os.path.join(b, "damage.json")))
    union = set(pa) | set(pb)
    shared = set(pa) & set(pb)
    return {
        "a": a,
        "b": b,
        "bonds_initiated": [da["bonds_initiated"], db["bonds_initiated"]],
        "broken": [len(pa), len(pb)],
        "tension": [sum(m == "tension" for m, _ in d.values()) for d in (pa, pb)],
        "shear": [sum(m == "shear" for m, _ in d.values()) for d in (pa, pb)],
        "shared": len(shared),
        "jaccard": len(shared) / len(union) if union else None,  # undefined: nothing broke
        "first_break_saturation": [da.get("first_break_saturation"), db.get("first_break_saturation")],
        "max_bond_utilisation": [da.get("max_bond_utilisation"), db.get("max_bond_utilisation")],
    }


CASES = [("mono100", s) for s in (100, 101, 102)] + [("mono1000", s) for s in (1000, 1001, 1002)]
STRENGTHS = ["2e-3", "1e-3"]
# (group directory, label) of the Yade variants of the cause studies, compared with dem-proc.
VARIANTS = [
    ("keep", "Yade, broken bonds kept as contacts (cause 1)"),
    ("maxforce", "Yade, also max ratio < 0.1 (cause 2)"),
    ("loaded", "Yade, xi over force-carrying interactions (cause 3)"),
    ("absolute", "Yade, with dem-proc's absolute stopping rule"),
]


def mean_sd(values):
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    m = sum(values) / len(values)
    if len(values) < 2:
        return f"{m:.3g}"
    sd = (sum((v - m) ** 2 for v in values) / (len(values) - 1)) ** 0.5
    return f"{m:.3g} ± {sd:.2g}"


def fmt(v, digits=3):
    return "-" if v is None else f"{v:.{digits}f}"


def table(sweep: str, out: str) -> None:
    def case(agg, seed, strength):
        return os.path.join(sweep, agg, "default", f"seed-{seed}", f"strength-{strength}")

    def mine(group, agg, seed, strength):
        d = os.path.join(out, group, f"{agg}-{seed}-{strength}")
        try:
            with open(os.path.join(d, "run.json")) as f:
                return d if json.load(f)["status"] == "completed" else None
        except (OSError, ValueError, KeyError):
            return None

    print("| aggregate | strength | seed | bonds dem-proc / Yade | broken dem-proc / Yade | "
          "shared | Jaccard | tension / shear dem-proc | tension / shear Yade | "
          "first break S dem-proc / Yade |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    summary = {}
    for strength in STRENGTHS:
        for agg, seed in CASES:
            y = mine("yade", agg, seed, strength)
            if y is None:
                continue
            c = compare(case(agg, seed, strength), y)
            summary.setdefault((agg, strength), []).append(c)
            s = c["first_break_saturation"]
            print(f"| {agg} | {strength} | {seed} | {c['bonds_initiated'][0]} / "
                  f"{c['bonds_initiated'][1]} | {c['broken'][0]} / {c['broken'][1]} | "
                  f"{c['shared']} | {fmt(c['jaccard'], 2)} | {c['tension'][0]} / {c['shear'][0]} | "
                  f"{c['tension'][1]} / {c['shear'][1]} | {fmt(s[0])} / {fmt(s[1])} |")
    print()
    print("| aggregate | strength | seeds | broken dem-proc | broken Yade | Jaccard | "
          "first break S dem-proc | first break S Yade |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for (agg, strength), rows in summary.items():
        print(f"| {agg} | {strength} | {len(rows)} | {mean_sd([r['broken'][0] for r in rows])} | "
              f"{mean_sd([r['broken'][1] for r in rows])} | {mean_sd([r['jaccard'] for r in rows])} | "
              f"{mean_sd([r['first_break_saturation'][0] for r in rows])} | "
              f"{mean_sd([r['first_break_saturation'][1] for r in rows])} |")
    print()
    # Each code against itself with check_interval 20, and the variants against both.
    pairs = [
        ("dem-proc: check_interval 10 / 20", lambda a, s, x: case(a, s, x),
         lambda a, s, x: mine("check20-dem-proc", a, s, x)),
        ("Yade: check_interval 10 / 20", lambda a, s, x: mine("yade", a, s, x),
         lambda a, s, x: mine("check20-yade", a, s, x)),
    ]
    for group, label in VARIANTS:
        pairs.append((f"dem-proc / {label}", lambda a, s, x: case(a, s, x),
                      lambda a, s, x, g=group: mine(g, a, s, x)))
        pairs.append((f"Yade / {label}", lambda a, s, x: mine("yade", a, s, x),
                      lambda a, s, x, g=group: mine(g, a, s, x)))
    # Compact: per variant and case set, the mean over seeds, against dem-proc and against Yade.
    print("| run | aggregate | strength | seeds | broken | Jaccard with dem-proc | "
          "Jaccard with Yade (as shipped) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    runs = [("dem-proc", None), ("dem-proc, check_interval 20", "check20-dem-proc"),
            ("Yade", "yade"), ("Yade, check_interval 20", "check20-yade")]
    runs += [(label, group) for group, label in VARIANTS]
    for label, group in runs:
        for strength in STRENGTHS:
            for agg in ("mono100", "mono1000"):
                got = []
                for a, seed in CASES:
                    if a != agg:
                        continue
                    d = case(a, seed, strength) if group is None else mine(group, a, seed, strength)
                    y = mine("yade", a, seed, strength)
                    if d is None:
                        continue
                    vs_dem = compare(case(a, seed, strength), d)
                    vs_yade = compare(y, d) if y is not None else None
                    got.append((vs_dem["broken"][1], vs_dem["jaccard"],
                                vs_yade["jaccard"] if vs_yade else None))
                if not got:
                    continue
                print(f"| {label} | {agg} | {strength} | {len(got)} | "
                      f"{mean_sd([g[0] for g in got])} | {mean_sd([g[1] for g in got])} | "
                      f"{mean_sd([g[2] for g in got])} |")
    print()
    print("| comparison | aggregate | strength | seed | broken A / B | Jaccard |")
    print("| --- | --- | --- | --- | --- | --- |")
    for label, first, second in pairs:
        for strength in STRENGTHS:
            for agg, seed in CASES:
                a, b = first(agg, seed, strength), second(agg, seed, strength)
                if a is None or b is None:
                    continue
                c = compare(a, b)
                print(f"| {label} | {agg} | {strength} | {seed} | {c['broken'][0]} / "
                      f"{c['broken'][1]} | {fmt(c['jaccard'], 2)} |")


def main(argv) -> int:
    adapter_options = []
    if "--" in argv:
        k = argv.index("--")
        argv, adapter_options = argv[:k], argv[k + 1 :]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("case")
    r.add_argument("out")
    r.add_argument("--engine", choices=["yade", "dem-proc"], default="yade")
    r.add_argument("--set", action="append", help="SECTION.KEY=TOML_VALUE, e.g. dem.check_interval=20")
    r.add_argument("--orchestrator", default=os.environ.get("DRYSIM_ORCHESTRATOR", DEFAULT_ORCHESTRATOR))
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    t = sub.add_parser("table")
    t.add_argument("sweep")
    t.add_argument("out")
    args = parser.parse_args(argv)
    if args.command == "run":
        return run(args, adapter_options)
    if args.command == "table":
        table(args.sweep, args.out)
        return 0
    print(json.dumps(compare(args.a, args.b)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
