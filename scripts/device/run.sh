#!/bin/bash
# Runs on the device machine (staged by scripts/device/stage.sh): the two
# commands of the `auto` comparison (`caustic bench --auto` at 512², then
# scripts/auto-check.sh at 1080p), then each integrator on the wide and
# the binary BVH at 1080p while the call's time allows. $OUT gets
# results.json, summary.md, renders.txt, bvh.txt and the logs (the tool
# returns at most 8 files), and the tables are printed.
set -u
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig
export XDG_RUNTIME_DIR=/tmp
D=.dev/device B=/tmp/caustic
gunzip -c $D/caustic.gz > $B; chmod +x $B
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
echo "start $SECONDS"
timeout 100 $B --adapter gpu bench --assets $D/assets --suite full --size 512 --max-spp 256 \
    --no-ablations --auto -o /tmp/bench > $OUT/bench.log 2>&1; echo "bench rc $? at $SECONDS"
cp /tmp/bench/results.json $OUT/; python3 scripts/device/auto-table.py /tmp/bench/results.json
timeout 70 scripts/auto-check.sh $B $D/assets /tmp/ac > $OUT/ac.log 2>&1; echo "ac rc $? at $SECONDS"
cat /tmp/ac/summary.md; cp /tmp/ac/summary.md /tmp/ac/renders.txt $OUT/
S=/tmp/ac/bench-scenes/scenes
: > $OUT/bvh.txt
for round in 1 2; do
  for s in showcase bunny materials hdri_spheres; do
    scene=$S/$s/scene.json; [ $s = materials ] && scene=/tmp/ac/materials.json
    for bvh in wide binary; do for i in megakernel wavefront; do
      [ $SECONDS -lt 200 ] || break 4
      t=$($B --adapter gpu render $scene --width 1920 --height 1080 --spp 256 --integrator $i --bvh $bvh -o /tmp/x.png | tr -d '\n')
      echo "$round $s $bvh $i $t" >> $OUT/bvh.txt
    done; done
  done
done
echo "end $SECONDS"
# scene, BVH, integrator: the render passes' seconds of each run.
python3 - $OUT/bvh.txt <<'PY'
import json, sys, collections
r = collections.defaultdict(list)
for line in open(sys.argv[1]):
    _, s, b, i, j = line.split(" ", 4)
    r[(s, b, i)].append(json.loads(j)["seconds"])
for k, v in r.items(): print(*k, " / ".join(f"{x:.3f}" for x in v))
PY
