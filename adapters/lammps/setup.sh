#!/usr/bin/env bash
# Creates the LAMMPS adapter's virtual environment, target/lammps-venv, from requirements.txt
# (pinned) and checks that the wheel has the packages and styles the adapter uses.
# Idempotent and cached: when the venv exists and was made from the same requirements, it does
# nothing. Usage: adapters/lammps/setup.sh [PYTHON]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="$root/target/lammps-venv"
python="${1:-python3}"
stamp="$venv/.drysim-requirements"
if [[ -f "$stamp" ]] && cmp -s "$stamp" "$here/requirements.txt"; then
    exit 0
fi
rm -rf "$venv"
"$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements.txt"
"$venv/bin/python" - <<'PY'
from mpi4py import MPI  # loads the wheel's libmpi before LAMMPS needs it
from lammps import lammps
lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
missing = [p for p in ("BPM", "GRANULAR") if not lmp.has_package(p)]
styles = [("bond", "bpm/rotational"), ("pair", "granular"), ("fix", "nve/bpm/sphere"),
          ("fix", "external"), ("fix", "damping/cundall"), ("fix", "wall/gran"),
          ("fix", "freeze"), ("fix", "store/force"), ("compute", "nbond/atom")]
missing += [f"{k} {s}" for k, s in styles if not lmp.has_style(k, s)]
if missing:
    raise SystemExit(f"the LAMMPS wheel lacks: {', '.join(missing)}")
lmp.close()
PY
cp "$here/requirements.txt" "$stamp"
echo "LAMMPS venv ready: $venv" >&2
