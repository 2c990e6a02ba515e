#!/bin/bash
# Samples/s of one server job (cornell_box.json, 256x256, 256 spp) with OIDN
# denoising its checkpoints on its own thread, and with OIDN absent (a-trous).
# usage: scripts/oidn-cost.sh CAUSTIC_BINARY OIDN_LIB_DIR (from the repository root;
# docs/benchmarks.md records the result)
B=$1; LIB=$2
run() {
  local port=$1; shift
  rm -rf /tmp/oc-$port
  env "$@" $B serve --addr 127.0.0.1:$port --data-dir /tmp/oc-$port --no-default-scene > /tmp/oc-$port.log 2>&1 &
  local pid=$!
  for i in $(seq 100); do curl -sf http://127.0.0.1:$port/readyz > /tmp/oc-ready-$port.json && break; sleep 0.5; done
  local body=$(python3 -c "import json;print(json.dumps({'scene': json.load(open('scenes/cornell_box.json')), 'settings': {'width':256,'height':256,'spp':256,'integrator':'megakernel'}}))")
  local id=$(curl -s -X POST -H 'content-type: application/json' -d "$body" http://127.0.0.1:$port/api/v1/jobs | python3 -c "import json,sys;print(json.load(sys.stdin)['id'])")
  while true; do
    local j=$(curl -s http://127.0.0.1:$port/api/v1/jobs/$id)
    if echo "$j" | grep -q '"state":"done"'; then echo "$j" | python3 -c "import json,sys;d=json.load(sys.stdin);print(d['denoiser'], d['elapsed_ms'], round(d['samples_per_second']), d['denoised_spp'])"; break; fi
    sleep 1
  done
  kill $pid; wait $pid 2>/dev/null
}
run 18181 CAUSTIC_OIDN_LIB=$LIB
run 18182 CAUSTIC_OIDN_LIB=/nonexistent/libOpenImageDenoise.so.2
