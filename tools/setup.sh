#!/usr/bin/env bash
# Installs what libgrind needs on a Debian machine, idempotently, without prompts.
#
# Why a script of its own: `./grind demo` and `./grind test` must work on a fresh machine
# with nothing installed by hand, and running them twice must not reinstall anything.
# Debian packages come from apt-get (only those missing are installed); Python packages
# go into a venv at .venv (from tools/requirements.txt), built on Debian's python3 so
# that the venv does not depend on whatever interpreter happens to be first on PATH.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

apt_packages=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libsundials-dev libsuitesparse-dev
  liblcm-dev liblcm-bin libglib2.0-dev libsystemd-dev
  python3 python3-venv python3-dev iproute2
  gnuplot-nox fonts-dejavu-core   # a run's pictures (tools/grindtools/plots.py)
  clang-14 libclang-rt-14-dev   # the fuzz targets (libFuzzer; tests/fuzz/README.md)
)

missing=()
for p in "${apt_packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [ "$status" = "install ok installed" ] || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  if [ "$(id -u)" -ne 0 ]; then
    echo "setup: error: packages are missing and this is not root; run as root or install: ${missing[*]}" >&2
    exit 1
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q || { echo "setup: error: apt-get update failed" >&2; exit 1; }
  apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

venv="$here/.venv"
req="$here/tools/requirements.txt"
want=$(sha256sum "$req" | cut -d' ' -f1)
# One stamp per requirements file installed (its hash in the name): a venv shared by
# several work trees (.venv a symbolic link) is brought up to each one's requirements
# once, without the trees undoing each other's stamps.
stamp="$venv/.requirements-$want"
if [ ! -x "$venv/bin/python" ]; then
  echo "setup: creating Python venv at $venv"
  /usr/bin/python3 -m venv "$venv"
fi
if [ ! -f "$stamp" ]; then
  echo "setup: installing the Python packages of tools/requirements.txt into $venv"
  "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$req"
  touch "$stamp"
fi
