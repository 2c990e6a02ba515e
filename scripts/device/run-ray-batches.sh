#!/bin/bash
# Runs on the device machine: issue 23's ray throughput by kind
# (`caustic bench --rays`, 1920x1080), secondary rays per pixel and as the
# full batch (at least one ray per pixel from the listed primary hits), on
# the Cornell box, showcase, the bunny and MetalRoughSpheresNoTextures
# (1.04M triangles). Staged by scripts/device/stage.sh; carry [".gl",
# ".dev/device"]. $OUT gets rays.log and the bench's summary.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
D=.dev/device B=/tmp/caustic
[ -x $B ] || { gunzip -c $D/caustic.gz > $B; chmod +x $B; }
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
timeout ${RAYS_SECONDS:-200} $B --adapter gpu bench --assets $D/assets --suite full \
    --only cornell_lambert,bunny,metal_rough_spheres,showcase --rays --no-ablations \
    --size 64 --max-spp 1 --reference-spp 4 -o /tmp/rays > $OUT/rays.log 2>&1
echo "rays bench rc $? at $SECONDS"
cp /tmp/rays/summary.md $OUT/rays-summary.md
grep -A14 -i "full batch" /tmp/rays/summary.md
