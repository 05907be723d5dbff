#!/bin/sh
# The DEM program of a coupled run with Yade's JCFpm: run-yade.sh [adapter options] serve ...
# Starts jcfpm_dem.py with the interpreter of target/yade-venv (examples/yade_dem/setup.sh), which
# sees Debian's yade and the pinned iceoryx2. exec keeps the process id: the orchestrator's child,
# its parent-pid check and Hello.process_id all name the Python process itself.
here=$(dirname "$0")
venv="$here/../../target/yade-venv"
if [ ! -x "$venv/bin/python" ]; then
    echo "ERROR $venv is missing: run examples/yade_dem/setup.sh" >&2
    exit 3
fi
# Yade's engines would start OpenMP threads competing with pnm-proc for the cores.
OMP_NUM_THREADS=1
export OMP_NUM_THREADS
exec "$venv/bin/python" "$here/jcfpm_dem.py" "$@"
