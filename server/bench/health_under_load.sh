#!/usr/bin/env bash
# /health latency while ten large JSON bodies decode (issue 14, item 2): starts a release
# amp-server on spare ports, uploads ten bodies of about 30 MB at once with curl, samples
# /health every 5 ms until all ten are answered, and prints p50 / p99 / max and the uploads'
# status codes.
# Build first: cargo build --release -p amp-server. Extra server flags: EXTRA="--decode-workers 1".
# The uploading curls run on the same machine at nice 19, standing in for remote clients.
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=target/release/amp-server
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
python3 - "$WORK/large.json" <<'PY'
import sys
values, size, n = [], 0, 0
while size < 30_000_000:
    v = f"{n % 1000}.{n % 97}"
    values.append(v)
    size += len(v) + 1
    n += 1
with open(sys.argv[1], "w") as f:
    f.write('{"scene": {"sceneId": "large", "map": {"polylines": [{"id": 1, "points": [')
    f.write(",".join(values))
    f.write("]}]}}}")
PY
# shellcheck disable=SC2086
$BIN --grpc-addr 127.0.0.1:50071 --http-addr 127.0.0.1:8091 --max-request-bytes 40000000 ${EXTRA:-} > "$WORK/server.log" 2>&1 &
SERVER=$!
trap 'kill $SERVER 2>/dev/null; rm -rf "$WORK"' EXIT
for _ in $(seq 1 120); do curl -sf localhost:8091/ready > /dev/null && break; sleep 0.5; done
UPLOADS=()
for _ in $(seq 1 10); do
    nice -n 19 curl -s -o /dev/null -w "%{http_code}\n" -H 'content-type: application/json' \
        --data-binary @"$WORK/large.json" localhost:8091/v1/predict >> "$WORK/uploads.txt" &
    UPLOADS+=($!)
done
# A new connection per probe, as a kubelet makes, from one process (a curl per sample would
# time process start-up on the busy cores as well).
# Sampled until every upload has its answer.
python3 - "$WORK/uploads.txt" <<'PY'
import http.client, os, sys, time
v = []
answered = lambda: os.path.exists(sys.argv[1]) and len(open(sys.argv[1]).readlines()) >= 10
while not answered():
    start = time.perf_counter()
    connection = http.client.HTTPConnection("127.0.0.1", 8091, timeout=10)
    connection.request("GET", "/health")
    assert connection.getresponse().status == 200
    connection.close()
    v.append((time.perf_counter() - start) * 1000)
    time.sleep(0.005)
v.sort()
print(f"/health: {len(v)} samples, p50 {v[len(v)//2]:.2f} ms, p99 {v[int(len(v)*0.99)]:.2f} ms, max {v[-1]:.2f} ms")
PY
wait "${UPLOADS[@]}"
echo "uploads (status: count):"
sort "$WORK/uploads.txt" | uniq -c
