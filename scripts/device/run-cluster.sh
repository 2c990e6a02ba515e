#!/bin/bash
# Runs on the device machine (staged by scripts/device/stage-cluster.sh):
# issue 37's figures of the cluster on one GPU. One job on the embedded
# server against the same job through the cluster with one worker on the
# same GPU at 1920x1080 x 4096 spp (a job of 10 s or more) and x 1024 spp
# (about 3 s), then 2 and 4 workers sharing the GPU at 1024 spp
# (scripts/cluster-bench.py), then one 1080p film's costs
# (examples/accumulation_cost.rs). $OUT gets cluster.jsonl and
# accumulation.jsonl. scripts/device/run-fleet.sh is the second call.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
D=.dev/cluster B=/tmp/caustic N=/tmp/nats-server
gunzip -c $D/caustic.gz > $B; gunzip -c $D/nats-server.gz > $N; chmod +x $B $N
gunzip -c $D/accumulation_cost.gz > /tmp/acc; chmod +x /tmp/acc
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
R=$OUT/cluster.jsonl
timeout 200 python3 scripts/cluster-bench.py $B --adapter gpu --nats $N --size 1920x1080 --spp 4096 \
    --configs embedded,1 --repeat 2 | tee -a $R
timeout 200 python3 scripts/cluster-bench.py $B --adapter gpu --nats $N --size 1920x1080 --spp 1024 \
    --configs embedded,1,2,4 --repeat 2 | tee -a $R
for spp in 16 256; do CAUSTIC_ADAPTER=gpu timeout 40 /tmp/acc 1920 1080 $spp | tee -a $OUT/accumulation.jsonl; done
echo "end $SECONDS"
