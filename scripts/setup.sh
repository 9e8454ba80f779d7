#!/usr/bin/env bash
# Set-up used by `make demo` and `make test`: system libraries, .venv, the package (with the
# test, dev and ray extras: pytest, ruff, mypy, ray).
#   scripts/setup.sh            venv + package (+ libusb-1.0-0 that open3d needs)
#   scripts/setup.sh --browser  also Debian's chromium, for the playback-page test
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}

apt_install() {
    # Install Debian packages when missing; only root can, others get told what to run.
    local missing=()
    for pkg in "$@"; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "ok installed" || missing+=("$pkg")
    done
    [ ${#missing[@]} -eq 0 ] && return 0
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
        echo "setup: installing ${missing[*]} (apt)"
        apt-get update -qq >/dev/null 2>&1 || true
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
    else
        echo "setup: please install: sudo apt-get install ${missing[*]}" >&2
        return 1
    fi
}

if [ "${1:-}" = "--browser" ]; then
    command -v chromium >/dev/null || apt_install chromium
    exit 0
fi

if command -v dpkg-query >/dev/null; then
    apt_install libusb-1.0-0
fi

if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv"
    "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
echo "setup: installing paintopt and its dependencies into .venv"
.venv/bin/python -m pip install -q -e '.[test,dev,ray]'
.venv/bin/python -c "import open3d, pinocchio, casadi, fcl, toppra, meshcat" \
    || { echo "setup: an import failed after install" >&2; exit 1; }
