#!/bin/bash
# Runs on the device machine: issue 23's trees. Whole 1920x1080 renders, two
# rounds interleaved, of the bench's generated scenes, materials, the Cornell
# box and MetalRoughSpheresNoTextures (1.04M triangles): each integrator on
# the wide and the binary BVH (the tree per integrator); then the bench's
# scheduling ablations, which it runs on materials. (Ray reordering, which
# this script also measured, was reverted after it: docs/benchmarks.md.) Staged by scripts/device/stage.sh; carry [".gl", ".dev/device"].
# RAYS_SPP (256) sets the renders' samples. $OUT gets renders.txt and the
# bench's summary.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
D=.dev/device B=/tmp/caustic
gunzip -c $D/caustic.gz > $B; chmod +x $B
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
SPP=${RAYS_SPP:-256}
$B --adapter gpu bench --assets $D/assets --suite full --size 16 --max-spp 1 --reference-spp 1 \
    --no-ablations --only showcase,bunny,hdri_spheres -o /tmp/bs > /dev/null 2>&1
S=/tmp/bs/scenes
declare -A scene=(
    [showcase]=$S/showcase/scene.json [bunny]=$S/bunny/scene.json [hdri_spheres]=$S/hdri_spheres/scene.json
    [materials]=scenes/materials.json [cornell_box]=scenes/cornell_box.json
    [metal_rough_spheres]=$D/assets/gltf/MetalRoughSpheresNoTextures/MetalRoughSpheresNoTextures.glb
)
# Warm the clocks and the driver's shader cache; not recorded.
$B --adapter gpu render ${scene[showcase]} --width 1920 --height 1080 --spp $SPP -o /tmp/x.png > /dev/null 2>&1
: > $OUT/renders.txt
for round in 1 2; do
    for s in showcase metal_rough_spheres bunny materials hdri_spheres cornell_box; do
        for config in "wavefront wide" "megakernel wide" "megakernel binary" "wavefront binary"; do
            [ $SECONDS -lt 420 ] || break 3
            set -- $config
            t=$($B --adapter gpu render ${scene[$s]} --width 1920 --height 1080 --spp $SPP \
                --integrator $1 --bvh $2 -o /tmp/x.png 2> /dev/null | tr -d '\n')
            echo "$round $s $1 $2 $t" >> $OUT/renders.txt
        done
    done
done
echo "renders end $SECONDS"
# scene, integrator, BVH: seconds and Mrays/s of each run.
python3 - $OUT/renders.txt <<'PY'
import json, sys, collections
r = collections.defaultdict(list)
for line in open(sys.argv[1]):
    _, s, i, b, j = line.split(" ", 4)
    try:
        d = json.loads(j)
    except ValueError:
        continue
    r[(s, i, b)].append(f"{d['seconds']:.3f} s {d['mrays_per_second']:.0f} Mrays/s")
for k, v in r.items():
    print(*k, " / ".join(v))
PY
left=$((560 - SECONDS))
[ $left -gt 30 ] && timeout $left $B --adapter gpu bench --assets $D/assets --suite full --size 512 \
    --max-spp 64 --reference-spp 256 --only materials -o /tmp/ab > $OUT/ablations.log 2>&1
echo "ablations rc $? at $SECONDS"
cp /tmp/ab/summary.md $OUT/ablations-summary.md 2> /dev/null && grep -i "wavefront" /tmp/ab/summary.md | head -40
