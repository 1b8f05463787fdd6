#!/usr/bin/env bash
# Tests of the LeRobot plugin python/lerobot_policy_act_velocity.
#
#   bash python/test.sh [pytest args...]        (from the repository root)
#
# Creates a Python 3.12 venv at ${TONAV_VENV:-python/.venv} (relative paths are taken from
# the repository root), installs python/requirements-ci.txt and the plugin (non-editable)
# unless they are already installed at the right versions, then runs pytest on
# python/lerobot_policy_act_velocity/tests with the extra arguments.
#
# The tests record a dataset with the Rust binary $TONAV_BIN (default
# target/debug/examples/tonav, built here first) and check parity with $TONAV_ACT_BIN
# (default target/debug/examples/act); without them they fail, or skip with
# TONAV_ALLOW_SKIP=1.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="${TONAV_VENV:-python/.venv}"
PLUGIN=python/lerobot_policy_act_velocity
REQUIREMENTS=python/requirements-ci.txt

CALLER=python/test.sh
# shellcheck source=python/venv.sh
source python/venv.sh

# The requirements, unless already there at the pinned versions.
if ! "$VPY" - <<'PYEOF'
import importlib.metadata as md
import sys

def version(name):
    try:
        return md.version(name)
    except md.PackageNotFoundError:
        return None

pinned = {"torch": "2.11.0", "torchvision": "0.26.0", "lerobot": "0.6.1"}
ok = all((version(k) or "").split("+")[0] == v for k, v in pinned.items())
av = version("av")
ok = ok and av is not None and int(av.split(".")[0]) < 16
# pytest and what lerobot[training] adds (dataset + training extras).
ok = ok and all(version(k) for k in ("pytest", "datasets", "accelerate", "pyarrow"))
sys.exit(0 if ok else 1)
PYEOF
then
    echo "python/test.sh: installing $REQUIREMENTS into $VENV"
    "$VPY" -m pip install --disable-pip-version-check -q -r "$REQUIREMENTS"
fi

# The plugin, reinstalled when its sources changed (a non-editable install is a copy).
HASH_FILE="$VENV/.lerobot_policy_act_velocity.sha256"
HASH="$(find "$PLUGIN/pyproject.toml" "$PLUGIN/README.md" "$PLUGIN/src" -type f ! -path '*/__pycache__/*' ! -path '*.egg-info/*' -print0 \
    | sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$HASH_FILE" 2>/dev/null || true)" != "$HASH" ] \
    || ! "$VPY" -c 'import importlib.metadata as m; m.version("lerobot_policy_act_velocity")' >/dev/null 2>&1; then
    echo "python/test.sh: installing ./$PLUGIN into $VENV"
    "$VPY" -m pip install --disable-pip-version-check -q --force-reinstall --no-deps "./$PLUGIN"
    rm -rf "$PLUGIN/build" "$PLUGIN"/src/*.egg-info
    echo "$HASH" >"$HASH_FILE"
fi

# The binaries the tests drive (tonav, act), from the current sources, in the profile
# `cargo test` builds with and the same packages and features as README.md's test command
# (tonav-dora left out: it would build the dora crates here): after it this only links
# the examples (seconds). Skipped when TONAV_BIN and TONAV_ACT_BIN name binaries.
if [ -z "${TONAV_BIN:-}" ] || [ -z "${TONAV_ACT_BIN:-}" ]; then
    echo "python/test.sh: building the examples the tests run (cargo build --profile test --workspace --all-features --exclude tonav-dora --examples)"
    cargo build --profile test --workspace --all-features --exclude tonav-dora --examples
fi

exec "$VPY" -m pytest "$PLUGIN/tests" "$@"
