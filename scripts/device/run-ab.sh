#!/bin/bash
# Runs on the device machine: the quick suite's samples/s with several
# builds in one call, on one card, alternating, AB_ROUNDS rounds (default 2).
# The builds are the stripped, gzipped release binaries in .dev/ab/*.gz,
# named for what they are (e.g. 1-c81a408.gz, 2-HEAD.gz; made with
# `strip -o .dev/ab/NAME target/release/caustic && gzip .dev/ab/NAME`).
# Carry [".gl", ".dev/ab"].
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
builds=""
for z in .dev/ab/*.gz; do
    b=$(basename "$z" .gz)
    gunzip -c "$z" > "/tmp/$b" && chmod +x "/tmp/$b" && builds="$builds $b"
done
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
for round in $(seq 1 "${AB_ROUNDS:-2}"); do
    for b in $builds; do
        start=$(date +%s)
        timeout 120 "/tmp/$b" --adapter gpu bench --assets tests/data --suite quick --size 512 \
            --max-spp 256 --no-ablations -o "/tmp/ab-$b-$round" > "/tmp/ab-$b-$round.log" 2>&1
        echo "== $b round $round (rc $?, $(( $(date +%s) - start )) s)"
        grep -E "^\| (cornell|materials|showcase)" "/tmp/ab-$b-$round/summary.md" | head -10 | cut -d'|' -f2,6,8
    done
done
