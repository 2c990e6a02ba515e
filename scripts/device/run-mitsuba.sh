#!/bin/bash
# Runs on the device machine (staged by stage.sh and stage-mitsuba.sh):
# caustic on the GPU's Vulkan beside Mitsuba 3's cuda_ad_rgb, equal spp, on
# the scenes Mitsuba renders exactly (`caustic export-mitsuba` refuses the
# others). The mitsuba wheel travels in two parts, .whl/a (a first call
# copies it to /tmp/wheelparts, outside the tree) and
# .whl/b (the next, on the still-warm machine), as one call's 64 MiB cannot
# hold it with the tree. $OUT gets the results for docs/benchmarks.md.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
B=/tmp/caustic
gunzip -c .dev/device/caustic.gz > $B; chmod +x $B
cat /tmp/wheelparts/mitsuba.part.* .whl/b/mitsuba.part.* > /tmp/mitsuba-3.9.1-cp312-cp312-manylinux_2_28_x86_64.whl
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site /tmp/mitsuba-3.9.1-cp312-cp312-manylinux_2_28_x86_64.whl .whl/b/drjit-*.whl || exit 1
export PYTHONPATH=/tmp/site
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
# The bench's bunny in the Cornell box (glass and mirror beside it), which
# export-mitsuba takes as it is.
$B --adapter gpu bench --assets .dev/device/assets --suite full --size 16 --max-spp 1 --reference-spp 1 \
    --no-ablations --only bunny -o /tmp/bs > /dev/null 2>&1
for spp in 64 256; do
    timeout 200 python3 scripts/mitsuba-compare.py $B --adapter gpu --variant cuda_ad_rgb \
        --spp $spp --size 512 --max-depth 32 --reference-spp 4096 -o /tmp/mc-$spp \
        tests/data/scenes/cornell_lambert.glb=tests/data/refs/cornell_lambert.exr \
        scenes/cornell_box.json scenes/cornell_lambert.json /tmp/bs/scenes/bunny/scene.json
    cp /tmp/mc-$spp/results.json $OUT/mitsuba-$spp.json
done
echo "session end $SECONDS"
