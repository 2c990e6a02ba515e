#!/usr/bin/env bash
# Mirrors the Dockerfile natively (CI has no Docker engine): the same release
# build, then the container's command with its environment, its HEALTHCHECK,
# and one job through the API. Keep it in step with the Dockerfile.
set -euo pipefail
cd "$(dirname "$0")/.."

cargo build --release --locked
bin=target/release/caustic
data=$(mktemp -d)
port=$((20000 + RANDOM % 20000))
export CAUSTIC_ADDR="127.0.0.1:$port" CAUSTIC_DATA_DIR="$data" MESA_SHADER_CACHE_DIR="$data/mesa-shader-cache"

# The image's shader-cache warm-up.
for integrator in megakernel wavefront; do
    "$bin" --adapter cpu render --width 16 --height 16 --spp 1 --integrator $integrator -o "$data/warm.png" 2>/dev/null >/dev/null
done
[ -d "$MESA_SHADER_CACHE_DIR" ] || { echo "container smoke: no shader cache in $MESA_SHADER_CACHE_DIR"; exit 1; }

"$bin" serve > "$data/server.log" 2>&1 &
pid=$!
trap 'kill $pid 2>/dev/null || true; rm -rf "$data"' EXIT

for _ in $(seq 100); do
    "$bin" healthcheck && break
    sleep 0.2
done
"$bin" healthcheck || { cat "$data/server.log"; exit 1; }

# The default scene was submitted at start-up; add a small job and wait for it.
job=$(curl -sf -X POST "http://$CAUSTIC_ADDR/api/v1/jobs" -H 'content-type: application/json' \
    -d "{\"scene\": $(cat scenes/cornell_box.json), \"settings\": {\"width\": 32, \"height\": 32, \"spp\": 4}}")
id=$(echo "$job" | sed -E 's/.*"id":"([^"]+)".*/\1/')
for _ in $(seq 300); do
    state=$(curl -sf "http://$CAUSTIC_ADDR/api/v1/jobs/$id" | sed -E 's/.*"state":"([a-z]+)".*/\1/')
    [ "$state" = done ] && break
    [ "$state" = failed ] && { echo "container smoke: job failed"; cat "$data/server.log"; exit 1; }
    sleep 0.2
done
[ "$state" = done ] || { echo "container smoke: job stuck in $state"; exit 1; }
curl -sf -o "$data/out.png" "http://$CAUSTIC_ADDR/api/v1/jobs/$id/image.png"
[ -s "$data/out.png" ]
kill -TERM $pid
wait $pid
echo "container smoke: ok"
