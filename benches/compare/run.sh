#!/usr/bin/env bash
# Runs deformd's engine bench, libigl and CGAL on the same meshes and
# scenarios, scores every output with metrics.py and prints one table.
#   benches/compare/run.sh [mesh ...]        (default: bar spot bunny)
# Needs benches/compare/install.sh first. BENCH_REPS (default 5) sets the
# repeats of every program; the outputs go to
# ${CARGO_TARGET_DIR:-$HOME/.cache/deformd-target}/compare-out/<mesh>/.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cache="${CARGO_TARGET_DIR:-$HOME/.cache/deformd-target}"
export CARGO_TARGET_DIR="$cache"
py="$cache/compare-venv/bin/python"
cgal="$cache/compare-build/cgal_arap"
out="$cache/compare-out"
reps="${BENCH_REPS:-5}"
[ -x "$py" ] && [ -x "$cgal" ] || { echo "run benches/compare/install.sh first" >&2; exit 1; }
[ $# -gt 0 ] || set -- bar spot bunny

meshes=""
for m in "$@"; do
  rm -rf "${out:?}/$m"
  mkdir -p "$out/$m"
  meshes="${meshes:+$meshes,}$m"
done

echo "== deformd (cargo bench --bench engine, BENCH_MESHES=$meshes)" >&2
jsonl="$out/deformd-all.jsonl"
(cd "$root" && BENCH_REPS="$reps" BENCH_MESHES="$meshes" BENCH_JSONL="$jsonl" \
  BENCH_POSITIONS_DIR="$out" cargo bench --locked --bench engine) >&2
for m in "$@"; do
  grep "\"mesh\":\"$m\"" "$jsonl" > "$out/$m/deformd.jsonl" || true
done

for m in "$@"; do
  obj="$root/tests/data/meshes/$m.obj"
  scen="$root/tests/data/scenarios/$m.json"
  echo "== libigl $m" >&2
  "$py" "$here/libigl_arap.py" "$obj" "$scen" "$out/$m" "$reps" > "$out/$m/libigl.jsonl"
  echo "== CGAL $m" >&2
  "$cgal" "$obj" "$scen" "$out/$m" "$reps" > "$out/$m/cgal.jsonl"
done

"$py" "$here/table.py" "$out" "$@"
