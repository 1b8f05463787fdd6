#!/usr/bin/env bash
# Tests of tonav-dora: its unit tests, and the dataflows run under the real dora daemon
# (tonav-dora/tests/dataflow.rs: the three tasks, and the faults).
#
#   bash dataflows/test.sh [cargo test args...]        (from anywhere)
#
# Installs the dora CLI (dora-rs-cli 1.1.0, dora-rs 1.1.0: the same 1.1 as
# dora-node-api) and pyarrow into the venv ${TONAV_VENV:-python/.venv} (created with
# Python 3.12 if missing, as python/test.sh does), then runs the mask bridge's tests
# (pytest dataflows/nodes) and
# `cargo test -p tonav-dora --all-features` with TONAV_DORA naming that CLI.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="${TONAV_VENV:-python/.venv}"

CALLER=dataflows/test.sh
# shellcheck source=python/venv.sh
source python/venv.sh

if ! "$VPY" - <<'PYEOF'
import importlib.metadata as md
import sys
def version(name):
    try:
        return md.version(name)
    except md.PackageNotFoundError:
        return None
ok = version("dora-rs-cli") == "1.1.0" and version("dora-rs") == "1.1.0" and all(
    version(k) for k in ("pyarrow", "numpy", "pytest"))
sys.exit(0 if ok else 1)
PYEOF
then
    echo "dataflows/test.sh: installing dora-rs-cli 1.1.0, dora-rs 1.1.0, pyarrow, numpy and pytest into $VENV"
    "$VPY" -m pip install --disable-pip-version-check -q dora-rs-cli==1.1.0 dora-rs==1.1.0 pyarrow numpy pytest
fi

VENV_ABS="$(cd "$VENV" && pwd)"
# Python nodes (tests/nodes/*.py) run with the active venv's interpreter.
export VIRTUAL_ENV="$VENV_ABS"
export PATH="$VENV_ABS/bin:$PATH"
export TONAV_DORA="$VENV_ABS/bin/dora"
"$TONAV_DORA" --version
# The mask bridge of the robot's dataflow, against the hub nodes' formats.
"$VPY" -m pytest dataflows/nodes -q
exec cargo test -p tonav-dora --all-features "$@"
