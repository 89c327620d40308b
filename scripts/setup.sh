#!/usr/bin/env bash
# Install the system libraries the build needs, when they are missing:
# OpenBLAS with LAPACK (clarabel's SDP cones) and libgfortran (OpenBLAS's
# LAPACK is Fortran), and a TrueType font for the report's figures
# (fonts-dejavu-core). Debian/Ubuntu only; elsewhere, install them yourself.
set -euo pipefail

missing=()
have_lib() { ldconfig -p 2>/dev/null | grep -q "$1" || compgen -G "/usr/lib/*/$1*" >/dev/null; }
have_lib libopenblas.so || missing+=(libopenblas-dev)
have_lib libgfortran.so || missing+=(gfortran)
[ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || missing+=(fonts-dejavu-core)

if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]} (system OpenBLAS/LAPACK for clarabel's SDP solver; a font for the plots)" >&2
  if ! command -v apt-get >/dev/null; then
    echo "setup: apt-get not found; install OpenBLAS (with LAPACK) and libgfortran by hand" >&2
    exit 2
  fi
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi
