#!/usr/bin/env bash
# Regenerate tests/data/meshes/armadillo_loop1.obj (15.5 MB, not committed):
# one Loop subdivision step of armadillo.obj by libigl 2.6.3, installed from PyPI
# into a private virtual environment under ${CARGO_TARGET_DIR:-target}/py.
# The result is checked against its sha256 (make_armadillo_loop1.py); an
# existing file with the right checksum is left alone.
#
# Usage: bash tests/data/make_armadillo_loop1.sh
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
out="$here/meshes/armadillo_loop1.obj"
expected=f3377fae73065aaacc58d6b7ee2dad6f574aec98f170f2c5e51491bcd8e0f4c3

if [ -f "$out" ] && [ "$(sha256sum "$out" | cut -d' ' -f1)" = "$expected" ]; then
  echo "$out is up to date"
  exit 0
fi

target="${CARGO_TARGET_DIR:-$root/target}"
venv="$target/py/libigl-2.6.3"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import igl' 2>/dev/null; then
  echo "installing libigl 2.6.3 into $venv"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check libigl==2.6.3
fi
"$venv/bin/python" "$here/make_armadillo_loop1.py" "$here/meshes/armadillo.obj" "$out"
