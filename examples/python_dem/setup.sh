#!/usr/bin/env bash
# Creates the Python DEM peer's virtual environment, target/python-dem-venv, from
# requirements.txt (pinned). Idempotent and cached: when the venv exists and was made from the
# same requirements, it does nothing. Usage: examples/python_dem/setup.sh [PYTHON]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="$root/target/python-dem-venv"
python="${1:-python3}"
stamp="$venv/.drysim-requirements"
if [[ -f "$stamp" ]] && cmp -s "$stamp" "$here/requirements.txt"; then
    exit 0
fi
rm -rf "$venv"
"$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements.txt"
"$venv/bin/python" -c "import iceoryx2, numpy"
cp "$here/requirements.txt" "$stamp"
echo "python DEM venv ready: $venv" >&2
