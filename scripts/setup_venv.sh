#!/usr/bin/env bash
# Create or refresh .venv with everything shapeuq needs (called by `make`; idempotent).
# - open3d needs the system library libusb-1.0: installed with apt-get when missing (as root),
#   otherwise we stop with a message that says what to install.
# - PyTorch: the CPU build. On the project's machines `pip install torch==2.13.0` takes the
#   CPU wheel that lies on disk; a plain `pip install torch` would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}

have_libusb() { ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so'; }
if ! have_libusb; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing libusb-1.0-0 (needed by open3d)" >&2
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
  fi
  if ! have_libusb; then
    echo "setup: open3d needs the system library libusb-1.0. Install it (Debian/Ubuntu:" >&2
    echo "       'sudo apt-get install libusb-1.0-0') and run make again." >&2
    exit 1
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV" >&2
  "$PYTHON" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
  echo "setup: installing $TORCH_SPEC (CPU build)" >&2
  "${PIP[@]}" install "$TORCH_SPEC" || {
    echo "setup: could not install $TORCH_SPEC. Install a CPU build of PyTorch into $VENV" >&2
    echo "       yourself (see pytorch.org, 'CPU' wheels) and run make again." >&2
    exit 1
  }
fi
echo "setup: installing shapeuq and its dependencies into $VENV" >&2
"${PIP[@]}" install -e ".[test,cluster]"
"$VENV/bin/python" -c "import open3d, torch, jax, numpyro, pyro, shapeuq" || {
  echo "setup: the environment was installed but an import fails (see above)" >&2; exit 1; }
