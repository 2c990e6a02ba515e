#!/bin/bash
# Runs on the device machine (staged by scripts/device/stage-cluster.sh,
# carry [".gl", ".dev/cluster"]): issue 37's fleet simulator
# (scripts/fleet-bench.py) on the host's cores, the replays rendered on its
# GPU: M = 8, 64 and 256 simulated GPUs of RATE pixel-samples per second
# (an H100's rate on the default scene: docs/benchmarks.md), each job
# sized to about 5 s of the fleet (1024 x M spp at 1920x1080) while a
# viewer watches; then 50 small jobs (512x512 x 64) over 1, 2, 4 and 8
# simulated GPUs, and --adapters 0 against 0,0 on the one GPU
# (scripts/devices-bench.py). $OUT gets fleet.jsonl and devices.jsonl.
# The whole does not fit one 600 s call: FLEET="8" (or "64 256") picks the
# fleet sizes, SMALL_JOBS=0 leaves out the 50 jobs and the device pool.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
D=.dev/cluster B=/tmp/caustic N=/tmp/nats-server
gunzip -c $D/caustic.gz > $B; gunzip -c $D/nats-server.gz > $N; chmod +x $B $N
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
nproc
RATE=${RATE:-4e8}
F=$OUT/fleet.jsonl
SMALL_JOBS=${SMALL_JOBS:-1}
for m in ${FLEET:-8 64 256}; do
    timeout 150 python3 scripts/fleet-bench.py $B --adapter gpu --nats $N --size 1920x1080 \
        --spp $((1024 * m)) --rate $RATE --workers $m | tee -a $F
done
if [ "$SMALL_JOBS" = 1 ]; then
    timeout 150 python3 scripts/fleet-bench.py $B --adapter gpu --nats $N --size 512x512 --spp 64 \
        --rate $RATE --workers 1,2,4,8 --jobs 50 --no-viewer | tee -a $F
    timeout 150 python3 scripts/devices-bench.py $B --configs "one;0;0,0" --size 1920x1080 --spp 4096 \
        --jobs 8 | tee -a $OUT/devices.jsonl
fi
echo "end $SECONDS"
