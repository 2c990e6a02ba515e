#!/bin/bash
# Runs on the device machine: issue 24's camera figures. A `caustic serve`
# on the GPU, then scripts/camera-latency.py at 512x512 and 1920x1080 on
# the Cornell box: a camera change (PATCH) to the first tile of the new
# view over the WebSocket, and new views per second while dragging (a move
# every 16 ms), with the stream's flow control and without. Stage the
# binary with `strip -o .dev/device/caustic target/release/caustic && gzip
# -f .dev/device/caustic`; carry [".gl", ".dev/device/caustic.gz"].
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
gunzip -c .dev/device/caustic.gz > /tmp/caustic; chmod +x /tmp/caustic
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
RUST_LOG=info,caustic::server::worker=debug /tmp/caustic --adapter gpu serve --addr 127.0.0.1:8089 --no-default-scene --no-oidn \
    --data-dir /tmp/camera-data > /tmp/serve.log 2>&1 &
python3 - <<'PY'
import time, urllib.request
for _ in range(150):
    try:
        urllib.request.urlopen("http://127.0.0.1:8089/readyz", timeout=2)
        break
    except Exception:
        time.sleep(0.2)
PY
for window in 262144 0; do
    echo "flow-control window $window bytes (0: off)"
    for size in "512 512" "1920 1080"; do
        CAMERA_WINDOW=$window timeout 60 python3 scripts/camera-latency.py \
            http://127.0.0.1:8089 scenes/cornell_box.json $size
    done
done
kill %1
# The server's side of each move, per job (one job per size and window):
# the wait for the pass in flight, and the move to the published frame.
python3 - <<'PY'
import re, statistics
jobs = {}
for line in open("/tmp/serve.log"):
    m = re.search(r"job=(\S+) (waited_ms|since_asked_ms)=([0-9.]+)", line)
    if m:
        jobs.setdefault(m[1], {}).setdefault(m[2], []).append(float(m[3]))
for job, figures in jobs.items():
    print(job, " ".join(f"{k} median {statistics.median(v):.1f} max {max(v):.1f} (n={len(v)})" for k, v in figures.items()))
PY
