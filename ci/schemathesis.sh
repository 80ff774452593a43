#!/usr/bin/env bash
# Property-based testing of the HTTP service against its own OpenAPI document
# (api/openapi.json): schemathesis generates requests from the schemas, valid and invalid,
# and fails on any 5xx response (not_a_server_error) or any response that does not match
# its documented schema (response_schema_conformance).
#
#   bash ci/schemathesis.sh            # defaults below
#   MAX_EXAMPLES=200 MAX_TIME=900 bash ci/schemathesis.sh
#
# The server runs with tight run limits so that generated runs stay short.
set -euo pipefail
cd "$(dirname "$0")/.."

MAX_EXAMPLES=${MAX_EXAMPLES:-40}   # test cases per operation
MAX_TIME=${MAX_TIME:-300}          # seconds for the whole schemathesis run

if ! command -v schemathesis >/dev/null 2>&1; then
    python3 -m pip install --quiet 'schemathesis>=4,<5'
fi

# Use the binary .ci/run's one release build made; build it only when it is missing.
bin=${EXCAVATOR_DYN_BIN:-${CARGO_TARGET_DIR:-target}/release/excavator-dyn}
[ -x "$bin" ] || cargo build --release --locked --bin excavator-dyn

# Schemathesis keeps a cache (.schemathesis/) in its working directory: run it from a
# scratch directory so that CI leaves the tree as it found it.
root=$PWD
bin=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")
work=$(mktemp -d)
log=$(mktemp)
"$bin" serve --addr 127.0.0.1:0 --log-format json \
    --max-samples 20000 --max-wall-time-s 5 --max-concurrent-runs 4 2>"$log" &
pid=$!
cleanup() {
    kill -TERM "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
    rm -f "$log"
    rm -rf "$work"
}
trap cleanup EXIT

port=""
for _ in $(seq 100); do
    port=$(grep -o 'listening on http://127.0.0.1:[0-9]*' "$log" | head -n1 | sed 's/.*://' || true)
    [ -n "$port" ] && break
    kill -0 "$pid" 2>/dev/null || { cat "$log" >&2; echo "the server did not start" >&2; exit 1; }
    sleep 0.1
done
[ -n "$port" ] || { cat "$log" >&2; echo "no listening line in the server log" >&2; exit 1; }
echo "server on port $port"

cd "$work"
schemathesis run "$root/api/openapi.json" \
    --url "http://127.0.0.1:$port" \
    --checks not_a_server_error,response_schema_conformance \
    --max-examples "$MAX_EXAMPLES" \
    --max-time "$MAX_TIME" \
    --workers 1 \
    --request-timeout 30 \
    --generation-database none \
    --no-color
