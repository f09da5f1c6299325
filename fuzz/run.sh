#!/usr/bin/env bash
# Build the fuzz targets and run each for a while on its seed corpus, one at a
# time; print per target the executions, libFuzzer's final coverage (cov, ft)
# and the crashes found. docs/testing.md ("Fuzzing") explains the workflow.
#
#   fuzz/run.sh [seconds-per-target] [target...]     default 300 s, every target
#
# Environment: FUZZ_TARGET_DIR (build output, default fuzz/target),
# SANITIZER (none | address, default none: safe Rust needs no ASan, and
# throughput doubles), JOBS (cargo build jobs). Needs cargo-fuzz
# (`cargo install cargo-fuzz --locked`); on a stable toolchain the nightly
# flags it uses are enabled with RUSTC_BOOTSTRAP=1.
#
# libFuzzer writes what it finds to a working corpus outside git
# ($FUZZ_TARGET_DIR/work/<target>, seeded from fuzz/corpus/<target>) and
# crashes, timeouts and out-of-memory inputs to fuzz/artifacts/<target>/.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
seconds="${1:-300}"
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(sed -n 's/^name = "\(.*\)"$/\1/p' "$here/Cargo.toml" | grep -v '^deformd-fuzz$')
fi
target_dir="${FUZZ_TARGET_DIR:-$here/target}"
sanitizer="${SANITIZER:-none}"
export RUSTC_BOOTSTRAP=1

# Longest input per target: meshes up to the seeds' size, bodies a few kB.
max_len() {
  case "$1" in
    import_glb | import_gltf) echo 65536 ;;
    import_obj | import_off) echo 65536 ;;
    *) echo 8192 ;;
  esac
}

cd "$root"
build=(cargo fuzz build -O -a -s "$sanitizer" --target-dir "$target_dir")
if [ -n "${JOBS:-}" ]; then build+=(--jobs "$JOBS"); fi
# One build of every target (cargo fuzz builds one target or all).
"${build[@]}"

triple="$(rustc -vV | sed -n 's/^host: //p')"
bin_dir="$target_dir/$triple/release"
summary=()
status=0
for t in "${targets[@]}"; do
  work="$target_dir/work/$t"
  artifacts="$here/artifacts/$t"
  mkdir -p "$work" "$artifacts"
  start="$target_dir/work/$t.start"
  touch "$start"
  log="$target_dir/work/$t.log"
  echo "== $t: ${seconds}s, -max_len=$(max_len "$t")"
  set +e
  "$bin_dir/$t" "$work" "$here/corpus/$t" \
    -max_total_time="$seconds" -max_len="$(max_len "$t")" \
    -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$artifacts/" >"$log" 2>&1
  rc=$?
  set -e
  execs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)"
  speed="$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)"
  last="$(grep -E '^#[0-9]+' "$log" | grep -E 'cov: ' | tail -1 || true)"
  cov="$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")"
  ft="$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")"
  corp="$(sed -n 's/.* corp: \([0-9]*\/[0-9a-zA-Z]*\).*/\1/p' <<<"$last")"
  crashes="$(find "$artifacts" -type f -newer "$start" \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) | wc -l)"
  line="$t: execs ${execs:-?} (${speed:-?}/s), cov ${cov:-?}, ft ${ft:-?}, corpus ${corp:-?}, crashes $crashes, exit $rc (log $log)"
  echo "$line"
  summary+=("$line")
  if [ "$rc" -ne 0 ] || [ "$crashes" -ne 0 ]; then status=1; fi
done
echo
echo "== summary"
printf '%s\n' "${summary[@]}"
exit "$status"
