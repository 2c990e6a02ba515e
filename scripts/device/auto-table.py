# Prints the `auto` array of a `caustic bench --auto` results.json as the
# table docs/benchmarks.md records (chose: m, w, or no trial).
import json, sys
d = json.load(open(sys.argv[1]))
print(d["adapter"], d["version"], d["date"])
print("| scene | megakernel s | wavefront s | auto s (chose) | pipelines ms (m / w / auto) | auto vs best | with pipelines |")
print("|---|---|---|---|---|---|---|")
short = {"megakernel": "m", "wavefront": "w", None: "no trial"}
for a in d["auto"]:
    f = lambda xs: " / ".join(f"{x:.3f}" for x in xs)
    auto = " / ".join(f"{s:.3f} ({short[c]})" for s, c in zip(a["auto_seconds"], a["auto_chose"]))
    mean = lambda xs: 1e3 * sum(xs) / len(xs)
    p = " / ".join(f"{mean(a[k + '_pipeline_seconds']):.0f}" for k in ("megakernel", "wavefront", "auto"))
    print(f"| {a['scene']} | {f(a['megakernel_seconds'])} | {f(a['wavefront_seconds'])} | {auto} | {p} | {100*a['auto_vs_best']:+.1f}% | {100*a['auto_vs_best_with_pipelines']:+.1f}% |")
