#!/bin/bash
# Runs on the device machine: the quick suite's samples/s with two builds in
# one call, on one card: the session's staged binary (.dev/device/caustic.gz,
# scripts/device/stage.sh) against the earlier one in .dev/cluster
# (stage-cluster.sh), and, where staged, a third in .dev/mid/caustic.gz
# (strip and gzip any commit's release build there). Carry [".gl",
# ".dev/device/caustic.gz", ".dev/cluster/caustic.gz", ".dev/mid"].
# What it checks: the glTF material's larger GPU struct and its specular
# texture reads (issue 20) cost the integrators nothing measurable.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
gunzip -c .dev/device/caustic.gz > /tmp/new; gunzip -c .dev/cluster/caustic.gz > /tmp/old
builds="old new"
if [ -e .dev/mid/caustic.gz ]; then gunzip -c .dev/mid/caustic.gz > /tmp/mid; builds="old mid new"; fi
chmod +x /tmp/new /tmp/old /tmp/mid 2>/dev/null
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
for round in 1 2; do
    for b in $builds; do
        timeout 120 /tmp/$b --adapter gpu bench --assets tests/data --suite quick --size 512 \
            --max-spp 256 --no-ablations -o /tmp/ab-$b-$round > /tmp/ab-$b-$round.log 2>&1
        echo "== $b round $round (rc $?)"
        grep -E "^\| (cornell|materials|showcase)" /tmp/ab-$b-$round/summary.md | head -10 | cut -d'|' -f2,6,8
    done
done
