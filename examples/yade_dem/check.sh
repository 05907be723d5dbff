#!/usr/bin/env bash
# Checks the Yade peer when Yade 2023.02a-1 is installed; exits 77 (skipped) when it is not.
# Not part of `cargo test --workspace`: installing Yade takes minutes (docs/yade-reference.md).
#   examples/yade_dem/check.sh            # unit checks (test_yade_dem.py), ~20 s CPU
#   DRYSIM_ORCHESTRATOR=target/release/orchestrator examples/yade_dem/check.sh
#                                         # + Mono 100 coupled with Yade and with dem-proc
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
if [[ "$(dpkg-query -W -f='${Version}' yade 2>/dev/null || true)" != "2023.02a-1" ]]; then
    echo "SKIP: yade 2023.02a-1 is not installed (examples/yade_dem/setup.sh installs it)" >&2
    exit 77
fi
"$here/setup.sh"
python="$root/target/yade-venv/bin/python"
OMP_NUM_THREADS=1 "$python" -W ignore -m unittest "$here/test_yade_dem.py"
orch="${DRYSIM_ORCHESTRATOR:-}"
[[ -n "$orch" ]] || { echo "no DRYSIM_ORCHESTRATOR: coupled check skipped" >&2; exit 0; }
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
# The same config with dem-proc: paths made absolute, [processes.dem] dropped.
"$python" - "$root/configs/mono100-yade.toml" "$tmp/dem-proc.toml" <<'PY'
import os, sys, tomllib
sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[1])) + "/../examples/yade_dem")
from reference import write_toml
src, dst = sys.argv[1:]
cfg = tomllib.load(open(src, "rb"))
base = os.path.dirname(os.path.abspath(src))
cfg["run"]["packing"] = os.path.join(base, cfg["run"]["packing"])
cfg["network"]["boundary_layer_packing"] = os.path.join(base, cfg["network"]["boundary_layer_packing"])
del cfg["processes"]
write_toml(dst, cfg)
PY
"$orch" run "$root/configs/mono100-yade.toml" --out "$tmp/yade" > "$tmp/yade.log" 2>&1 ||
    { tail -20 "$tmp/yade.log"; exit 1; }
"$orch" run "$tmp/dem-proc.toml" --out "$tmp/dem-proc" > "$tmp/dem-proc.log" 2>&1 ||
    { tail -20 "$tmp/dem-proc.log"; exit 1; }
"$python" - "$tmp/yade" "$tmp/dem-proc" <<'PY'
import json, sys
yade, dem = (json.load(open(d + "/damage.json")) for d in sys.argv[1:])
steps = [sum(1 for _ in open(d + "/steps.csv")) for d in sys.argv[1:]]
assert yade["bonds_initiated"] == dem["bonds_initiated"] > 0, (yade["bonds_initiated"], dem["bonds_initiated"])
assert steps[0] == steps[1], steps
assert yade["coupling_steps"] == dem["coupling_steps"], (yade["coupling_steps"], dem["coupling_steps"])
print(f"coupled Mono 100: {yade['bonds_initiated']} bonds in both, broken Yade "
      f"{yade['bonds_broken']} / dem-proc {dem['bonds_broken']}, {steps[0] - 1} steps")
PY
