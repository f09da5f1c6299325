#!/usr/bin/env bash
# Installs what the comparison needs, outside the clone:
# - a Python venv with numpy, scipy and libigl's wheel (libigl 2.6);
# - Debian's libcgal-dev and libeigen3-dev (header-only; CGAL's deformation
#   solves with Eigen);
# - the CGAL runner, compiled with g++ -O2.
# Everything goes under ${CARGO_TARGET_DIR:-$HOME/.cache/deformd-target}.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
cache="${CARGO_TARGET_DIR:-$HOME/.cache/deformd-target}"
venv="$cache/compare-venv"
build="$cache/compare-build"
python="${PYTHON:-python3}"

if ! dpkg -s libcgal-dev libeigen3-dev >/dev/null 2>&1; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get install -y libcgal-dev libeigen3-dev
fi

if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/pip" install -q numpy scipy 'libigl==2.6.*'
"$venv/bin/python" -c 'import igl, numpy, scipy; print("libigl", igl.__file__)'

mkdir -p "$build"
g++ -O2 -std=c++17 -DNDEBUG -DCGAL_EIGEN3_ENABLED -I/usr/include/eigen3 \
  -o "$build/cgal_arap" "$here/cgal_arap.cpp" -lgmp -lmpfr
echo "built $build/cgal_arap"
