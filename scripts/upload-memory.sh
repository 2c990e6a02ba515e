#!/usr/bin/env bash
# Peak memory (VmHWM) of `caustic serve` while it accepts one large JSON
# submission: N spheres (default 700000, about 57 MB of JSON) at 8x8, 1 spp.
# Usage: scripts/upload-memory.sh [CAUSTIC_BINARY] [SPHERES]
set -euo pipefail
bin=${1:-target/release/caustic}
spheres=${2:-700000}
work=$(mktemp -d)
trap 'kill $pid 2>/dev/null || true; rm -rf "$work"' EXIT
python3 - "$spheres" >"$work/body.json" <<'PY'
import sys, json
n = int(sys.argv[1])
shapes = ",".join(
    '{"type":"sphere","center":[%.4f,%.4f,%.4f],"radius":0.004,"material":"white"}'
    % ((i % 100) * 0.02 - 1, ((i // 100) % 100) * 0.02, (i // 10000) * -0.02)
    for i in range(n))
print('{"scene":{"camera":{"position":[0,1,3.4],"look_at":[0,1,0],"vfov":40},'
      '"materials":{"white":{"type":"diffuse","albedo":[0.7,0.7,0.7]},'
      '"light":{"type":"emissive","emission":[5,5,5]}},'
      '"shapes":[' + shapes + ',{"type":"sphere","center":[0,3,0],"radius":0.5,"material":"light"}]},'
      '"settings":{"width":8,"height":8,"spp":1}}')
PY
"$bin" serve --addr 127.0.0.1:0 --no-default-scene --no-oidn --data-dir "$work/data" >"$work/out" 2>"$work/err" &
pid=$!
for _ in $(seq 100); do grep -q serving "$work/out" 2>/dev/null && break; sleep 0.1; done
addr=$(sed -n 's/caustic is serving on http:\/\///p' "$work/out")
idle=$(awk '/VmHWM/ {print $2}' /proc/$pid/status)
start=$(date +%s.%N)
code=$(curl -s -o "$work/reply" -w '%{http_code}' -H 'content-type: application/json' --data-binary @"$work/body.json" "http://$addr/api/v1/jobs")
took=$(echo "$(date +%s.%N) - $start" | bc)
peak=$(awk '/VmHWM/ {print $2}' /proc/$pid/status)
echo "body $(stat -c %s "$work/body.json") bytes, HTTP $code in ${took} s; peak RSS before $((idle / 1024)) MiB, after $((peak / 1024)) MiB"
