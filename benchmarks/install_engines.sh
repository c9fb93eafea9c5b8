#!/usr/bin/env bash
# Install the reference DEM engines used by benchmarks/compare_b1.py (Debian bookworm packages):
#   liggghts     3.8.0+repack1  -> /usr/bin/liggghts      (MPI build; library deps pulled in automatically)
#   openmpi-bin  4.1.4          -> /usr/bin/mpirun (alternative -> orterun), needed for "mpirun -np 2 liggghts"
#   yade         2023.02a       -> /usr/bin/yade          (OpenMP build; "yade -j T")
# Idempotent: does nothing when all three commands are already present; runs "apt-get update" only
# when a needed package has no install candidate (empty or stale package lists).
# usage: bash benchmarks/install_engines.sh [--check]    (--check: only report, exit 1 if something is missing)
set -euo pipefail

declare -A PKG_OF=( [liggghts]=liggghts [yade]=yade [mpirun]=openmpi-bin )
missing_pkgs=()
for cmd in liggghts yade mpirun; do
    if command -v "$cmd" >/dev/null 2>&1; then
        echo "install_engines: $cmd present ($(command -v "$cmd"))"
    else
        echo "install_engines: $cmd missing (package ${PKG_OF[$cmd]})"
        missing_pkgs+=("${PKG_OF[$cmd]}")
    fi
done

if [ "${#missing_pkgs[@]}" -eq 0 ]; then
    echo "install_engines: nothing to do"
    exit 0
fi
if [ "${1:-}" = "--check" ]; then
    exit 1
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
        echo "install_engines: not root and no sudo; cannot install ${missing_pkgs[*]}" >&2; exit 1
    fi
fi
export DEBIAN_FRONTEND=noninteractive

need_update=0
for p in "${missing_pkgs[@]}"; do
    cand="$(apt-cache policy "$p" 2>/dev/null | awk '/Candidate:/ {print $2}')"
    if [ -z "$cand" ] || [ "$cand" = "(none)" ]; then need_update=1; fi
done
if [ "$need_update" -eq 1 ]; then
    echo "install_engines: apt-get update"
    $SUDO apt-get update
fi

echo "install_engines: apt-get install -y ${missing_pkgs[*]}"
$SUDO apt-get install -y "${missing_pkgs[@]}"

for cmd in liggghts yade mpirun; do
    command -v "$cmd" >/dev/null 2>&1 || { echo "install_engines: $cmd still missing" >&2; exit 1; }
done
echo "install_engines: done"
