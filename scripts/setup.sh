#!/usr/bin/env bash
# Install the system libraries the build needs, when they are missing:
# OpenBLAS with LAPACK (clarabel's SDP cones) and libgfortran (OpenBLAS's
# LAPACK is Fortran), pkg-config (how openblas-src finds OpenBLAS), and a
# TrueType font for the report's figures (fonts-dejavu-core). Debian/Ubuntu
# only; elsewhere, install them yourself. Then forgets a build of
# openblas-src made before OpenBLAS was there (see below).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib/apt.sh

missing=()
have_lib() { ldconfig -p 2>/dev/null | grep -q "$1" || compgen -G "/usr/lib/*/$1*" >/dev/null; }
have_lib libopenblas.so || missing+=(libopenblas-dev)
have_lib libgfortran.so || missing+=(gfortran)
command -v pkg-config >/dev/null || missing+=(pkg-config)
[ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || missing+=(fonts-dejavu-core)
apt_install setup "system OpenBLAS/LAPACK for clarabel's SDP solver, pkg-config to find it; a font for the plots" "${missing[@]}"

# openblas-src's build script asks pkg-config for OpenBLAS once and cargo
# keeps its answer: a build from before OpenBLAS (or pkg-config) was
# installed keeps linking without OpenBLAS's directory. Such a cached answer
# has no link-search line; when pkg-config finds OpenBLAS now, forget it, so
# that the next build asks again.
if pkg-config --exists openblas 2>/dev/null; then
  target=${CARGO_TARGET_DIR:-target}
  for output in "$target"/*/build/openblas-src-*/output; do
    [ -f "$output" ] && ! grep -q '^cargo:rustc-link-search' "$output" || continue
    profile=$(basename "$(dirname "$(dirname "$(dirname "$output")")")")
    echo "setup: $output was written before pkg-config found OpenBLAS; cleaning openblas-src ($profile) so its build script runs again" >&2
    if [ "$profile" = debug ]; then cargo clean -q -p openblas-src; else cargo clean -q -p openblas-src --profile "$profile"; fi
  done
fi
