#!/bin/bash
# Runs on the device machine: the quick suite's samples/s with two builds in
# one call, on one card: the session's staged binary (.dev/device/caustic.gz,
# scripts/device/stage.sh) against the earlier one in .dev/cluster
# (stage-cluster.sh). Carry [".gl", ".dev/device/caustic.gz", ".dev/cluster"].
# What it checks: the glTF material's larger GPU struct and its specular
# texture reads (issue 20) cost the integrators nothing measurable.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
gunzip -c .dev/device/caustic.gz > /tmp/new; gunzip -c .dev/cluster/caustic.gz > /tmp/old
chmod +x /tmp/new /tmp/old
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
for round in 1 2; do
    for b in old new; do
        timeout 120 /tmp/$b --adapter gpu bench --assets tests/data --suite quick --size 512 \
            --max-spp 256 --no-ablations -o /tmp/ab-$b-$round > /tmp/ab-$b-$round.log 2>&1
        echo "== $b round $round (rc $?)"
        grep -E "^\| (cornell|materials|showcase)" /tmp/ab-$b-$round/summary.md | head -10 | cut -d'|' -f2,6,8
    done
done
