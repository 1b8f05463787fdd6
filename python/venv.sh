# Sourced by python/test.sh and dataflows/test.sh: makes the project's Python 3.12
# virtual environment $VENV (relative to the repository root, the current directory)
# if it is missing, and sets VPY to its interpreter. $CALLER names the script in
# messages.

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
        echo "$CALLER: Python 3.12 not found (no python3.12 on PATH, none under \$(pyenv root)/versions/3.12*); the project's Python tools (lerobot 0.6.1) need it" >&2
        exit 1
    }
    echo "$CALLER: creating $VENV with $PY"
    "$PY" -m venv "$VENV"
fi
VPY="$VENV/bin/python"
"$VPY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' || {
    echo "$CALLER: $VENV is not a Python 3.12 venv; remove it or set TONAV_VENV" >&2
    exit 1
}

