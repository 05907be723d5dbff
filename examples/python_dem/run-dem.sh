#!/bin/sh
# Starts dem.py with the interpreter of target/python-dem-venv (examples/python_dem/setup.sh).
# exec keeps the process id: the orchestrator's child, its parent-pid check and Hello.process_id
# all name the Python process itself.
here=$(dirname "$0")
exec "$here/../../target/python-dem-venv/bin/python" "$here/dem.py" "$@"
