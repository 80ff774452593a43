#!/usr/bin/env bash
# Soak: the release server under full load on loopback for a few minutes (wrk with more
# connections than run slots, so some requests are shed with 503), RSS sampled every 10 s;
# then SIGTERM while the load goes on. Passes when every response is 200 or 503, RSS does
# not grow beyond SOAK_RSS_SLACK_KIB after the warm-up, and the server drains and exits 0.
#
#   bash bench/soak.sh                 # 180 s
#   SOAK_SECONDS=600 bash bench/soak.sh
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${SOAK_SECONDS:-180}
slack=${SOAK_RSS_SLACK_KIB:-8192}
bin=${EXCAVATOR_DYN_BIN:-${CARGO_TARGET_DIR:-target}/release/excavator-dyn}
command -v wrk >/dev/null || { echo "soak: needs wrk (apt-get install wrk)" >&2; exit 2; }
[ -x "$bin" ] || cargo build --release --locked --bin excavator-dyn
[ -f bench/default-request.json ] || "$bin" example > bench/default-request.json

log=$(mktemp)
"$bin" serve --addr 127.0.0.1:0 --log-format json --drain-timeout-s 5 2>"$log" &
pid=$!
trap 'kill -KILL $pid 2>/dev/null || true; rm -f "$log"' EXIT
port=""
for _ in $(seq 100); do
  port=$(grep -o 'listening on http://127.0.0.1:[0-9]*' "$log" | head -n1 | sed 's/.*://' || true)
  [ -n "$port" ] && break
  sleep 0.1
done
[ -n "$port" ] || { cat "$log" >&2; exit 1; }
url="http://127.0.0.1:$port/v1/runs"
rss() { awk '/VmRSS/ {print $2}' "/proc/$pid/status"; }

echo "soak: warm-up 10 s"
wrk -t2 -c4 -d10s -s bench/wrk-statuses.lua "$url" >/dev/null
base=$(rss)
echo "soak: ${seconds} s at full load (4 connections, 2 run slots); RSS after warm-up ${base} KiB"
wrk -t2 -c4 -d"${seconds}s" -s bench/wrk-statuses.lua "$url" >"$log.wrk" &
wrk_pid=$!
peak=$base
while kill -0 "$wrk_pid" 2>/dev/null; do
  sleep 10
  now=$(rss)
  [ "$now" -gt "$peak" ] && peak=$now
  echo "  RSS ${now} KiB"
done
wait "$wrk_pid"
cat "$log.wrk"
bad=$(grep '^statuses' "$log.wrk" | tr ' ' '\n' | grep '=' | grep -v -E '^(200|503)=' || true)
fail=0
if [ -n "$bad" ]; then echo "soak: FAIL: statuses other than 200/503: $bad"; fail=1; fi
if grep -q 'errors connect=0 read=0 write=0 timeout=0' "$log.wrk"; then :; else
  echo "soak: FAIL: socket errors during the soak"; fail=1
fi
growth=$((peak - base))
echo "soak: RSS ${base} KiB after warm-up, peak ${peak} KiB (+${growth} KiB, slack ${slack})"
[ "$growth" -le "$slack" ] || { echo "soak: FAIL: RSS grew"; fail=1; }

echo "soak: the hostile corpus (tests/hostile/corpus.json) five times over, RSS before and after"
before=$(rss)
python3 - "$port" <<'PY'
import http.client, json, sys
port = int(sys.argv[1])
cases = json.load(open("tests/hostile/corpus.json"))
bad = 0
for _ in range(5):
    for c in cases:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        headers = {"Content-Type": c["content_type"]} if c["content_type"] else {}
        conn.request("POST", "/v1/runs", body=c["body"].encode(), headers=headers)
        r = conn.getresponse()
        r.read()
        if r.status != c["status"]:
            bad += 1
            print(f"  {c['name']}: {r.status}, expected {c['status']}")
        conn.close()
print(f"  {5 * len(cases)} hostile requests, {bad} with an unexpected status")
sys.exit(1 if bad else 0)
PY
after=$(rss)
echo "soak: RSS ${before} KiB before the corpus, ${after} KiB after"
[ $((after - before)) -le "$slack" ] || { echo "soak: FAIL: RSS did not return to its level"; fail=1; }

echo "soak: SIGTERM under load"
wrk -t2 -c4 -d10s -s bench/wrk-statuses.lua "$url" >/dev/null 2>&1 &
sleep 3
t0=$(date +%s%N)
kill -TERM "$pid"
code=0
wait "$pid" || code=$?
ms=$(( ($(date +%s%N) - t0) / 1000000 ))
wait || true
echo "soak: server exited with $code after ${ms} ms"
[ "$code" -eq 0 ] || { echo "soak: FAIL: exit code $code"; fail=1; }
if [ "$fail" -eq 0 ]; then echo "soak: passed"; else echo "soak: failed"; exit 1; fi
