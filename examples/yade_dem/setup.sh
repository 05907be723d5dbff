#!/usr/bin/env bash
# Installs Yade 2023.02a-1 from Debian (pinned) and creates the Yade peer's virtual environment,
# target/yade-venv, on Debian's python3 with the system packages visible (yade lives there) plus
# requirements.txt (pinned). Idempotent and cached: when yade is at that version and the venv was
# made from the same requirements, it does nothing. Usage: examples/yade_dem/setup.sh
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="$root/target/yade-venv"
yade_version="2023.02a-1"
# yade's own interpreter (the shebang of /usr/bin/yade-double); the venv must use the same one.
python=/usr/bin/python3
installed="$(dpkg-query -W -f='${Version}' yade 2>/dev/null || true)"
if [[ "$installed" != "$yade_version" ]]; then
    if [[ "$(id -u)" != 0 ]]; then
        echo "ERROR yade $yade_version is not installed (found: '${installed:-none}'); run as root:" >&2
        echo "  apt-get update && apt-get install -y yade=$yade_version" >&2
        exit 3
    fi
    apt-get install -y "yade=$yade_version" >&2 || {
        apt-get update >&2
        apt-get install -y "yade=$yade_version" >&2
    }
fi
stamp="$venv/.drysim-requirements"
if [[ -f "$stamp" ]] && cmp -s "$stamp" "$here/requirements.txt"; then
    exit 0
fi
rm -rf "$venv"
"$python" -m venv --system-site-packages "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements.txt"
OMP_NUM_THREADS=1 "$venv/bin/python" -c "
import sys, iceoryx2, numpy
sys.path.insert(1, '/usr/lib/x86_64-linux-gnu/yade-double/py')
import yade
assert yade.config.version == '2023.02a', yade.config.version
" >/dev/null
cp "$here/requirements.txt" "$stamp"
echo "Yade DEM venv ready: $venv" >&2
