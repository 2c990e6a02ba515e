#!/bin/bash
# Runs on the device machine (staged by scripts/device/stage.sh): the two
# commands of the `auto` comparison (`caustic bench --auto` at 512², then
# scripts/auto-check.sh at 1080p). $OUT gets results.json, summary.md,
# renders.txt and the logs, and the tables are printed. Each integrator on
# the wide and the binary BVH: scripts/device/run-rays.sh.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
D=.dev/device B=/tmp/caustic
gunzip -c $D/caustic.gz > $B; chmod +x $B
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
echo "start $SECONDS"
timeout 100 $B --adapter gpu bench --assets $D/assets --suite full --size 512 --max-spp 256 \
    --no-ablations --auto -o /tmp/bench > $OUT/bench.log 2>&1; echo "bench rc $? at $SECONDS"
cp /tmp/bench/results.json $OUT/; python3 scripts/device/auto-table.py /tmp/bench/results.json
timeout 70 scripts/auto-check.sh $B $D/assets /tmp/ac > $OUT/ac.log 2>&1; echo "ac rc $? at $SECONDS"
cat /tmp/ac/summary.md; cp /tmp/ac/summary.md /tmp/ac/renders.txt $OUT/
