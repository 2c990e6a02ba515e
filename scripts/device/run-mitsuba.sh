#!/bin/bash
# Runs on the device machine (staged by stage.sh and stage-mitsuba.sh):
# caustic on the GPU's Vulkan beside Mitsuba 3's cuda_ad_rgb, equal spp, on
# the scenes Mitsuba renders exactly (`caustic export-mitsuba` refuses the
# others). $OUT gets results.json and the table for docs/benchmarks.md.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
B=/tmp/caustic
gunzip -c .dev/device/caustic.gz > $B; chmod +x $B
pip install --no-index --find-links .dev/wheels mitsuba==3.9.1 drjit==1.5.0 numpy > /dev/null
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
for spp in 64 256; do
    timeout 240 python3 scripts/mitsuba-compare.py $B --adapter gpu --variant cuda_ad_rgb \
        --spp $spp --size 512 --max-depth 32 --reference-spp 4096 -o /tmp/mc-$spp \
        tests/data/scenes/cornell_lambert.glb=tests/data/refs/cornell_lambert.exr \
        scenes/cornell_box.json scenes/cornell_lambert.json
    cp /tmp/mc-$spp/results.json $OUT/mitsuba-$spp.json
done
echo "session end $SECONDS"
