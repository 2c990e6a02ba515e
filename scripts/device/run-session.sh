#!/bin/bash
# Every staged GPU measurement in one device call (the tool lends a machine
# rarely): the cluster path (scripts/device/run-cluster.sh, staged by
# stage-cluster.sh) and adaptive sampling (run-adaptive.sh, the binary
# staged by stage.sh). Carry [".gl", ".dev/device/caustic.gz", ".dev/cluster"]
# (the whole of .dev/device with its assets would pass the tool's 64 MiB).
set -u
ADAPTIVE_SECONDS=90 bash scripts/device/run-adaptive.sh
bash scripts/device/run-cluster.sh
echo "session end $SECONDS"
