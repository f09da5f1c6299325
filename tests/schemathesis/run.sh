#!/usr/bin/env bash
# Contract fuzz: schemathesis generates requests from proto/openapi.yaml, sends
# them to a live deformd and checks the answers against the spec (no 5xx,
# documented status codes, content types, headers and response schemas).
#
# Usage: tests/schemathesis/run.sh [BINARY | CARGO_TARGET_DIR] [SCHEMATHESIS OPTIONS...]
#   Builds nothing: give it the release binary (.ci/run builds it with
#   `cargo build --release --locked --bin deformd`) or a target dir holding
#   release/deformd. Default: $CARGO_TARGET_DIR/release/deformd. Further
#   arguments go to `schemathesis run`, e.g. `--include-operation-id addStrokes`
#   or `--exclude-operation-id alignSession`.
# Environment: SCHEMATHESIS_MAX_EXAMPLES (default 50), SCHEMATHESIS_SEED
#   (default 1, so CI runs are reproducible), DEFORMD_VENV (default
#   $HOME/.cache/deformd-venv: schemathesis is installed there once, pinned by
#   requirements.txt, and reused).
# Exit status: schemathesis's, or non-zero when the server fails to start or to
# shut down cleanly on SIGTERM.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"

arg="${1:-${CARGO_TARGET_DIR:-$root/target}}"
if [ "$#" -gt 0 ]; then shift; fi
if [ -d "$arg" ]; then bin="$arg/release/deformd"; else bin="$arg"; fi
if [ ! -x "$bin" ]; then
  echo "run.sh: no deformd binary at $bin (cargo build --release --locked --bin deformd)" >&2
  exit 2
fi

venv="${DEFORMD_VENV:-$HOME/.cache/deformd-venv}"
want="$(sed -n 's/^schemathesis==//p' "$here/requirements.txt")"
if ! "$venv/bin/schemathesis" --version 2>/dev/null | grep -qx "schemathesis, version $want"; then
  echo "== installing schemathesis $want into $venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$here/requirements.txt"
fi

tmp="$(mktemp -d)"
pid=""
cleanup() {
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then kill -KILL "$pid" 2>/dev/null || true; fi
  rm -rf "$tmp"
}
trap cleanup EXIT

DEFORMD_BIND=127.0.0.1:0 DEFORMD_DATA_DIR="$tmp/data" DEFORMD_LOG="${DEFORMD_LOG:-warn}" \
  DEFORMD_AUTH_TOKENS="" "$bin" >"$tmp/stdout" 2>"$tmp/stderr" &
pid=$!

addr=""
for _ in $(seq 1 300); do
  addr="$(sed -n 's#^listening on \(http://[^ ]*\).*#\1#p' "$tmp/stdout" | head -n 1)"
  [ -n "$addr" ] && break
  if ! kill -0 "$pid" 2>/dev/null; then break; fi
  sleep 0.1
done
if [ -z "$addr" ]; then
  echo "run.sh: deformd did not print 'listening on http://ADDR'" >&2
  cat "$tmp/stderr" >&2
  exit 1
fi
# The server binds first, then loads templates and sessions: wait for /ready.
if ! "$venv/bin/python" - "$addr/ready" <<'PY'
import sys, time, urllib.request, urllib.error
deadline = time.time() + 60
while time.time() < deadline:
    try:
        with urllib.request.urlopen(sys.argv[1], timeout=5) as r:
            if r.status == 200:
                sys.exit(0)
    except (urllib.error.URLError, OSError):
        pass
    time.sleep(0.1)
sys.exit(1)
PY
then
  echo "run.sh: $addr/ready did not answer 200 within 60 s" >&2
  tail -n 40 "$tmp/stderr" >&2
  exit 1
fi
# The session the hooks send the sketch operations to (see hooks.py): one on
# the built-in `bar` template, opened before the fuzzing starts.
fuzz_session="$("$venv/bin/python" - "$addr" <<'PY'
import json, sys, urllib.request
req = urllib.request.Request(
    sys.argv[1] + "/v1/sessions",
    data=json.dumps({"template": "bar"}).encode(),
    headers={"content-type": "application/json"},
)
with urllib.request.urlopen(req, timeout=60) as r:
    summary = json.load(r)
print(summary["id"], summary["vertices"])
PY
)" || { echo "run.sh: could not open a session on bar" >&2; exit 1; }
read -r DEFORMD_FUZZ_SESSION DEFORMD_FUZZ_VERTICES <<<"$fuzz_session"
export DEFORMD_FUZZ_SESSION DEFORMD_FUZZ_VERTICES
echo "== schemathesis $want against $addr (sketches on session $DEFORMD_FUZZ_SESSION, $DEFORMD_FUZZ_VERTICES vertices)"

started=$(date +%s)
set +e
(
  cd "$tmp"  # schemathesis and hypothesis write their scratch files here
  SCHEMATHESIS_HOOKS="$here/hooks.py" timeout 600 "$venv/bin/schemathesis" run "$root/proto/openapi.yaml" \
    --url "$addr" \
    --checks not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,response_schema_conformance \
    --max-examples "${SCHEMATHESIS_MAX_EXAMPLES:-50}" \
    --seed "${SCHEMATHESIS_SEED:-1}" \
    --generation-database none \
    --request-timeout 30 \
    --no-color \
    "$@"
)
status=$?
set -e
echo "== schemathesis finished in $(( $(date +%s) - started )) s with status $status"

kill -TERM "$pid"
server_status=0
wait "$pid" || server_status=$?
pid=""
if [ "$server_status" -ne 0 ]; then
  echo "run.sh: deformd exited with $server_status after SIGTERM (0 expected); its stderr:" >&2
  tail -n 40 "$tmp/stderr" >&2
  [ "$status" -eq 0 ] && status=1
fi
exit "$status"
