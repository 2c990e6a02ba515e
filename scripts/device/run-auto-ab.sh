#!/bin/bash
# Runs on the device machine: `caustic bench --auto` at 512² (the short
# jobs, where `auto` decides whether to build the wavefront at all) with
# several builds in one call, on one card, alternating, AB_ROUNDS rounds
# (default 1). The builds are stripped release binaries compressed with xz
# (a third smaller than gzip, so two fit one call's carry beside the
# assets) in .dev/ab2/NAME.xz (`strip -o /tmp/NAME target/release/caustic
# && xz -9 -c /tmp/NAME > .dev/ab2/NAME.xz`); assets staged by
# scripts/device/stage.sh. Carry [".gl", ".dev/ab2", ".dev/device/assets"].
# $OUT/NAME-ROUND.json gets each bench's results.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
builds=""
for z in .dev/ab2/*.xz; do
    b=$(basename "$z" .xz)
    xz -dc "$z" > "/tmp/$b" && chmod +x "/tmp/$b" && builds="$builds $b"
done
for round in $(seq 1 "${AB_ROUNDS:-1}"); do
    for b in $builds; do
        timeout 100 "/tmp/$b" --adapter gpu bench --assets .dev/device/assets --suite full \
            --size 512 --max-spp 256 --no-ablations --auto -o "/tmp/auto-$b-$round" \
            > "/tmp/auto-$b-$round.log" 2>&1
        echo "== $b round $round (rc $?, at $SECONDS s)"
        cp "/tmp/auto-$b-$round/results.json" "$OUT/$b-$round.json"
        python3 scripts/device/auto-table.py "/tmp/auto-$b-$round/results.json" | tail -9
    done
done
