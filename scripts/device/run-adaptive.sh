#!/bin/bash
# Runs on the device machine (the binary staged by scripts/device/stage.sh;
# the quick suite's assets are the repository's tests/data): adaptive
# against uniform sampling, the time each takes to every quick-suite scene's
# relMSE target at 512x512 (`caustic bench --adaptive`). $OUT gets
# adaptive.json and the summary; docs/benchmarks.md, "Adaptive sampling",
# takes the table.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
D=.dev/device B=/tmp/caustic
gunzip -c $D/caustic.gz > $B; chmod +x $B
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
# ADAPTIVE_SIZE / ADAPTIVE_SPP choose the image (default 512x512, 256 spp),
# ADAPTIVE_GOAL what the threshold bounds (tiles, the default, or image).
# ADAPTIVE_TILE the tile side (16 or 8), ADAPTIVE_TAG the output files' suffix,
# ADAPTIVE_ONLY a comma-separated list of scenes; RUST_LOG=caustic::render=debug
# logs every pass and check (the log is in $OUT). ADAPTIVE_SUITE=full takes
# the full suite's scenes from the staged assets; ADAPTIVE_BIN another binary.
B=${ADAPTIVE_BIN:-$B}
suite=${ADAPTIVE_SUITE:-quick}
assets=tests/data
[ "$suite" = quick ] || assets=$D/assets
timeout ${ADAPTIVE_SECONDS:-240} $B --adapter gpu bench --assets $assets --suite $suite --size ${ADAPTIVE_SIZE:-512} \
    --max-spp ${ADAPTIVE_SPP:-256} --no-ablations --adaptive --adaptive-goal ${ADAPTIVE_GOAL:-tiles} \
    --adaptive-tile ${ADAPTIVE_TILE:-16} ${ADAPTIVE_ONLY:+--only $ADAPTIVE_ONLY} \
    -o /tmp/adaptive > $OUT/adaptive${ADAPTIVE_TAG:-}.log 2>&1
echo "adaptive bench rc $? at $SECONDS"
cp /tmp/adaptive/results.json $OUT/adaptive${ADAPTIVE_TAG:-}.json
cp /tmp/adaptive/summary.md $OUT/adaptive${ADAPTIVE_TAG:-}-summary.md
cat /tmp/adaptive/summary.md
