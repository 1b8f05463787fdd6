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

# The first Python 3.12 that runs: python3.12 on the PATH (a pyenv shim there may
# exist without 3.12 being selected, so each candidate is tried), then pyenv's 3.12.x.
find_python312() {
    local candidates=()
    if command -v python3.12 >/dev/null 2>&1; then
        candidates+=("$(command -v python3.12)")
    fi
    if command -v pyenv >/dev/null 2>&1; then
        local root
        root="$(pyenv root)"
        while IFS= read -r c; do
            candidates+=("$c")
        done < <(ls -d "$root"/versions/3.12*/bin/python 2>/dev/null | sort -V -r)
    fi
    local c
    for c in "${candidates[@]}"; do
        if "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' >/dev/null 2>&1; then
            echo "$c"
            return
        fi
    done
    return 1
}

if [ ! -x "$VENV/bin/python" ]; then
    PY="$(find_python312)" || {
        echo "python/test.sh: Python 3.12 not found (no python3.12 on PATH, none under \$(pyenv root)/versions/3.12*); lerobot 0.6.1 needs it" >&2
        exit 1
    }
    echo "python/test.sh: creating $VENV with $PY"
    "$PY" -m venv "$VENV"
fi
VPY="$VENV/bin/python"
"$VPY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' || {
    echo "python/test.sh: $VENV is not a Python 3.12 venv; remove it or set TONAV_VENV" >&2
    exit 1
}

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
# `cargo test` builds with: after `cargo test --workspace --all-features` this only links
# the examples (seconds). Skipped when TONAV_BIN and TONAV_ACT_BIN name binaries.
if [ -z "${TONAV_BIN:-}" ] || [ -z "${TONAV_ACT_BIN:-}" ]; then
    echo "python/test.sh: building the examples the tests run (cargo build --profile test --examples)"
    cargo build --profile test --workspace --all-features --examples
fi

exec "$VPY" -m pytest "$PLUGIN/tests" "$@"
