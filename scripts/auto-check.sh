#!/bin/bash
# Whole 1920x1080 renders (256 spp) with each integrator and with `auto`,
# two runs each, interleaved: the check behind the `auto` policy's target
# (within 5% of the faster integrator; docs/benchmarks.md, "The `auto`
# policy") at a size `caustic bench --auto` cannot run (its sizes are 512
# over a power of two; it makes the same check at those).
#
# usage: scripts/auto-check.sh CAUSTIC_BINARY ASSETS_DIR OUT_DIR
#   ASSETS_DIR: the shared test data (../shared, or a copy holding
#   gltf/Avocado, hdri/, meshes/stanford-bunny.obj). Env: ADAPTER (gpu),
#   SPP (256), WIDTH/HEIGHT (1920/1080); small values make a dry run on
#   lavapipe.
# Writes OUT_DIR/renders.txt (tag, integrator asked for, the render's JSON
# summary per line) and, where python3 exists, OUT_DIR/summary.md.
set -eu
B=$1 ASSETS=$2 OUT=$3
ADAPTER=${ADAPTER:-gpu} SPP=${SPP:-256} WIDTH=${WIDTH:-1920} HEIGHT=${HEIGHT:-1080}
HERE=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$OUT"
: > "$OUT/renders.txt"

# The bench's generated scenes (showcase, bunny, hdri_spheres) with their assets.
"$B" --adapter "$ADAPTER" bench --assets "$ASSETS" --suite full --size 16 --max-spp 1 \
    --reference-spp 1 --no-ablations --only showcase,bunny,hdri_spheres -o "$OUT/bench-scenes" > /dev/null
S=$OUT/bench-scenes/scenes
cp "$HERE/../scenes/materials.json" "$OUT/materials.json"

render() { # scene-name scene integrator
    local summary
    summary=$("$B" --adapter "$ADAPTER" render "$2" --width "$WIDTH" --height "$HEIGHT" \
        --spp "$SPP" --integrator "$3" -o "$OUT/last.png" | tr -d '\n')
    echo "$1 $3 $summary" >> "$OUT/renders.txt"
    echo "$1 $3 done" >&2
}

# Warm the GPU clocks and the driver's shader cache; not recorded.
"$B" --adapter "$ADAPTER" render "$S/showcase/scene.json" --width "$WIDTH" --height "$HEIGHT" \
    --spp "$SPP" -o "$OUT/last.png" > /dev/null

for _ in 1 2; do
    for s in showcase bunny materials hdri_spheres; do
        scene=$S/$s/scene.json
        [ $s = materials ] && scene=$OUT/materials.json
        for i in megakernel wavefront auto; do render $s "$scene" $i; done
    done
done
rm -f "$OUT/last.png"

command -v python3 > /dev/null || exit 0
python3 - "$OUT/renders.txt" > "$OUT/summary.md" <<'EOF'
import collections, json, sys
runs = collections.defaultdict(lambda: collections.defaultdict(list))
adapter = None
for line in open(sys.argv[1]):
    tag, asked, summary = line.split(" ", 2)
    summary = json.loads(summary)
    adapter = summary["adapter"]
    # What the trial chose; the integrator of the job's last pass can be a
    # trial or warm-up pass.
    trial = summary["auto_trial_seconds_per_row_sample"]
    chose = summary["integrator"] if asked != "auto" else (
        "no trial" if trial is None else min(trial, key=trial.get))
    runs[tag][asked].append((summary["seconds"], summary["pipeline_ms"] / 1e3, chose))
mean = lambda xs, pipelines=False: sum(s + p * pipelines for s, p, _ in xs) / len(xs)
def vs_best(r, pipelines):
    best = min(mean(r["megakernel"], pipelines), mean(r["wavefront"], pipelines))
    return f"{100 * (mean(r['auto'], pipelines) / best - 1):+.1f}%"
print(f"{adapter}, 2 runs each; seconds are the render passes, pipelines the mean")
print("pipeline creation of each; auto vs best by means\n")
print("| scene | megakernel s | wavefront s | auto s (chose) | pipelines ms (m / w / auto) | auto vs best | with pipelines |")
print("|---|---|---|---|---|---|---|")
for tag, r in runs.items():
    times = lambda k: " / ".join(f"{s:.3f}" for s, _, _ in r[k])
    auto = " / ".join(f"{s:.3f} ({chose})" for s, _, chose in r["auto"])
    pipelines = " / ".join(f"{1e3 * (mean(r[k], True) - mean(r[k])):.1f}" for k in ("megakernel", "wavefront", "auto"))
    print(f"| {tag} | {times('megakernel')} | {times('wavefront')} | {auto} | {pipelines} | {vs_best(r, False)} | {vs_best(r, True)} |")
EOF
cat "$OUT/summary.md"
