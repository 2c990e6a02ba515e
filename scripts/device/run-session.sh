#!/bin/bash
# Every staged GPU measurement in one device call (the tool lends a machine
# rarely): the cluster path (scripts/device/run-cluster.sh, staged by
# stage-cluster.sh) and adaptive sampling (run-adaptive.sh, staged by
# stage.sh). Carry [".gl", ".dev/device", ".dev/cluster"].
set -u
ADAPTIVE_SECONDS=100 bash scripts/device/run-adaptive.sh
bash scripts/device/run-cluster.sh
echo "session end $SECONDS"
