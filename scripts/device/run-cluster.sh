#!/bin/bash
# Runs on the device machine (staged by scripts/device/stage-cluster.sh): one
# job on the embedded server against the same job on the cluster path with
# one worker on the same GPU, at 1920x1080 x 1024 spp and at 512x512 x 256
# spp (scripts/cluster-bench.py), then one 1080p unit's costs
# (examples/accumulation_cost.rs). $OUT gets cluster.jsonl and accumulation.jsonl.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
D=.dev/cluster B=/tmp/caustic N=/tmp/nats-server
gunzip -c $D/caustic.gz > $B; gunzip -c $D/nats-server.gz > $N; chmod +x $B $N
gunzip -c $D/accumulation_cost.gz > /tmp/acc; chmod +x /tmp/acc
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
R=$OUT/cluster.jsonl
timeout 250 python3 scripts/cluster-bench.py $B --adapter gpu --nats $N --size 1920x1080 --spp 1024 \
    --configs embedded,1 --repeat 2 | tee -a $R
timeout 120 python3 scripts/cluster-bench.py $B --adapter gpu --nats $N --size 512x512 --spp 256 \
    --configs embedded,1,2 --repeat 2 | tee -a $R
for spp in 16 256; do CAUSTIC_ADAPTER=gpu timeout 60 /tmp/acc 1920 1080 $spp | tee -a $OUT/accumulation.jsonl; done
echo "end $SECONDS"
