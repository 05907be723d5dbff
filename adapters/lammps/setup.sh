#!/usr/bin/env bash
# Creates the LAMMPS adapter's virtual environment, target/lammps-venv, from requirements.txt
# (pinned), checks that the wheel has the packages and styles the adapter uses, and compiles the
# bond kernel (bond_kernel.c) into the venv. Idempotent and cached: when the venv exists and was
# made from the same requirements and kernel source, it does nothing.
# Usage: adapters/lammps/setup.sh [PYTHON]; the C compiler is $CC (default cc).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="$root/target/lammps-venv"
python="${1:-python3}"
stamp="$venv/.drysim-requirements"
kernel="$venv/lib/drysim_bond_kernel.so"
# -ffp-contract=off: no fused multiply-add, so every operation rounds as in
# examples/python_dem/pair_law.py (the kernel is tested against it bit for bit).
cflags=(-std=c99 -O2 -fPIC -shared -ffp-contract=off -Wall -Wextra -Werror)
kernel_stamp="$venv/.drysim-kernel"
kernel_id() { { sha256sum "$here/bond_kernel.c"; echo "${CC:-cc} ${cflags[*]}"; } | sha256sum; }
compile_kernel() {
    "${CC:-cc}" "${cflags[@]}" -o "$kernel.tmp" "$here/bond_kernel.c" -lm
    mv "$kernel.tmp" "$kernel"
    kernel_id > "$kernel_stamp"
}
if [[ -f "$stamp" ]] && cmp -s "$stamp" "$here/requirements.txt"; then
    if [[ ! -f "$kernel" ]] || ! kernel_id | cmp -s - "$kernel_stamp"; then
        compile_kernel
    fi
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
styles = [("atom", "bpm/sphere"), ("bond", "zero"), ("pair", "granular"),
          ("fix", "nve/sphere"), ("fix", "external"),
          ("fix", "property/atom"), ("compute", "pair/local")]
missing += [f"{k} {s}" for k, s in styles if not lmp.has_style(k, s)]
if missing:
    raise SystemExit(f"the LAMMPS wheel lacks: {', '.join(missing)}")
lmp.close()
PY
compile_kernel
cp "$here/requirements.txt" "$stamp"
echo "LAMMPS venv ready: $venv" >&2
