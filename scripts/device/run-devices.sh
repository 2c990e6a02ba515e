#!/bin/bash
# Runs on the device machine: issue 25's figures. `caustic serve` over 1, 2,
# 4 and 8 GPUs of the host (as many as it has) with `--adapters`, and the
# one-device path beside `--adapters 0` (target: no measurable overhead)
# and `--adapters 0,0` (two devices on one GPU: the units' and merges'
# cost): one 1920x1080 job of 4096 spp on the default scene and on
# MetalRoughSpheresNoTextures (1.04M triangles), then 8 small jobs at once
# (scripts/devices-bench.py). Stage the binary with `strip -o
# .dev/device/caustic target/release/caustic && gzip -f .dev/device/caustic`;
# carry [".gl", ".dev/device/caustic.gz",
# ".dev/device/assets/gltf/MetalRoughSpheresNoTextures"]. GLB_SPP=1024
# shortens the triangle-heavy job where device time is short.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
gunzip -c .dev/device/caustic.gz > /tmp/caustic; chmod +x /tmp/caustic
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
gpus=$(nvidia-smi -L | wc -l)
configs="one;0"
[ "$gpus" -eq 1 ] && configs="$configs;0,0"
for n in 2 4 8; do
    [ "$n" -le "$gpus" ] && configs="$configs;$(seq -s, 0 $((n - 1)))"
done
echo "configs: $configs"
python3 scripts/devices-bench.py /tmp/caustic --configs "$configs" --size 1920x1080 --spp 4096 \
    --glb .dev/device/assets/gltf/MetalRoughSpheresNoTextures/MetalRoughSpheresNoTextures.glb \
    --glb-spp "${GLB_SPP:-4096}" --jobs 8
echo "end $SECONDS"
