#!/usr/bin/env bash
# Sets up a fresh machine for drapecell: the system library open3d needs, a virtual environment in
# .venv, and the package with its test extras (editable, so the checkout is what runs).
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")"

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
    echo "bootstrap: installing libusb-1.0-0 (open3d needs it)"
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null
fi

PYTHON="${PYTHON:-python3.11}"
command -v "$PYTHON" >/dev/null || PYTHON=python3
if [ ! -x .venv/bin/python ]; then
    echo "bootstrap: creating .venv with $("$PYTHON" --version)"
    "$PYTHON" -m venv .venv
    .venv/bin/python -m pip install -q --upgrade pip
fi
echo "bootstrap: installing drapecell and its pinned dependencies into .venv (log: .venv/bootstrap-pip.log)"
if ! .venv/bin/python -m pip install -q --disable-pip-version-check -e ".[test,cluster]" > .venv/bootstrap-pip.log 2>&1; then
    tail -n 30 .venv/bootstrap-pip.log >&2
    echo "bootstrap: pip install failed; the whole log is .venv/bootstrap-pip.log" >&2
    exit 1
fi
.venv/bin/python -c "import drapecell.core, open3d, placo, ruckig, zenoh, torch" \
    || { echo "bootstrap: the environment does not import; see the messages above" >&2; exit 1; }
echo "bootstrap: ready (.venv)"
