#!/usr/bin/env python3
"""caustic beside Mitsuba 3 on the same machine, at equal spp.

For each SCENE=REFERENCE pair (or SCENE, whose reference Mitsuba renders at
--reference-spp): `caustic export-mitsuba` writes the scene as
Mitsuba renders it exactly (it refuses what Mitsuba would render
differently), caustic renders it (`caustic render`, its JSON summary's
`seconds`: passes only), Mitsuba renders it (one untimed warm-up render
compiles its kernels, then the timed one), and the script measures
both images' relMSE against the common reference (caustic's metric,
computed here on both). Since relMSE falls as
1/spp, the time each takes to the smaller of the two errors is
seconds x relMSE / target; the table says which gets there first.

  python3 scripts/mitsuba-compare.py target/release/caustic --adapter cpu \\
      --variant llvm_ad_rgb --spp 16 --size 512 --max-depth 32 -o /tmp/mc \\
      tests/data/scenes/cornell_lambert.glb=tests/data/refs/cornell_lambert.exr

Needs `pip install mitsuba==3.9.1 numpy` (drjit 1.5.0), and for llvm_ad_rgb
Debian's libllvm19; cuda_ad_rgb needs the NVIDIA driver.
scripts/device/run-mitsuba.sh runs it on the GPU machine.
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def run(cmd, output=None):
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        # The NVIDIA driver of the GPU machine can crash in its teardown at
        # exit, after the render's summary and files are out.
        if output and os.path.exists(output) and out.stdout.strip():
            print(f"note: {cmd[0]} exited with {out.returncode} after writing its results", file=sys.stderr)
            return out.stdout
        sys.exit(f"{' '.join(cmd)} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return out.stdout


def compare(image, reference):
    """relMSE as caustic's metrics (mean over pixels and channels of
    (c - r)^2 / (r^2 + 1e-2)) and the per-channel mean ratios."""
    rel_mse = float(np.mean((image - reference) ** 2 / (reference ** 2 + 1e-2)))
    ratio = (image.reshape(-1, 3).mean(0) / reference.reshape(-1, 3).mean(0)).tolist()
    return {"rel_mse": rel_mse, "mean_ratio": ratio}


def mitsuba_scene(mi, desc, folder, spp):
    s = desc["sensor"]
    T = mi.ScalarTransform4f
    sensor = {
        "type": "perspective" if s["aperture_radius"] == 0 else "thinlens",
        "fov_axis": "y",
        "fov": s["fov_y_degrees"],
        "to_world": T().look_at(origin=s["position"], target=s["target"], up=s["up"]),
        "film": {"type": "hdrfilm", "width": s["width"], "height": s["height"],
                 "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        "sampler": {"type": "independent", "sample_count": spp},
    }
    if s["aperture_radius"] > 0:
        sensor["aperture_radius"] = s["aperture_radius"]
        sensor["focus_distance"] = s["focus_distance"]
    scene = {"type": "scene",
             "integrator": {"type": "path", "max_depth": desc["max_depth"]},
             "sensor": sensor}
    def emitter(e):
        # Colours as Mitsuba's rgb spectra.
        return {k: {"type": "rgb", "value": v} if k in ("radiance", "intensity") else v for k, v in e.items()}

    for i, shape in enumerate(desc["shapes"]):
        entry = dict(shape)
        if entry["type"] == "ply":
            entry["filename"] = os.path.join(folder, entry["filename"])
        if "emitter" in entry:
            entry["emitter"] = emitter(entry["emitter"])
        scene[f"shape_{i}"] = entry
    for i, e in enumerate(desc["emitters"]):
        scene[f"emitter_{i}"] = emitter(e)
    return scene


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("caustic")
    p.add_argument("pairs", nargs="+", help="SCENE=REFERENCE.exr, or SCENE alone: Mitsuba renders the reference")
    p.add_argument("--reference-spp", type=int, default=1024)
    p.add_argument("--adapter", default="gpu")
    p.add_argument("--variant", default="cuda_ad_rgb")
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--size", type=int, default=512)
    p.add_argument("--max-depth", type=int, default=32)
    p.add_argument("-o", "--output", required=True)
    a = p.parse_args()
    import mitsuba as mi
    mi.set_variant(a.variant)
    os.makedirs(a.output, exist_ok=True)
    rows = []
    for pair in a.pairs:
        scene_path, _, reference = pair.partition("=")
        name = os.path.splitext(os.path.basename(scene_path))[0]
        if name == "scene":
            # The bench's generated scenes are DIR/NAME/scene.json.
            name = os.path.basename(os.path.dirname(os.path.abspath(scene_path)))
        folder = os.path.join(a.output, name)
        size = ["--width", str(a.size), "--height", str(a.size)]
        run([a.caustic, "export-mitsuba", scene_path, *size, "--max-depth", str(a.max_depth), "-o", folder])
        desc = json.load(open(os.path.join(folder, "scene.json")))
        caustic_exr = os.path.join(folder, "caustic.exr")
        summary = json.loads(run([a.caustic, "--adapter", a.adapter, "render", scene_path, *size,
                                  "--spp", str(a.spp), "--max-depth", str(a.max_depth),
                                  "-o", os.path.join(folder, "caustic.png"), "--exr", caustic_exr],
                                 output=caustic_exr).splitlines()[-1])
        scene = mi.load_dict(mitsuba_scene(mi, desc, folder, a.spp))
        if not reference:
            # No reference given: Mitsuba renders one (a distinct seed).
            reference = os.path.join(folder, "reference.exr")
            mi.Bitmap(mi.render(scene, spp=a.reference_spp, seed=1 << 20)).write(reference)
        mi.render(scene, spp=1)  # compiles the kernels
        start = time.perf_counter()
        image = mi.render(scene, spp=a.spp)
        mi.Bitmap(image)  # waits for the result
        mitsuba_s = time.perf_counter() - start
        mitsuba_exr = os.path.join(folder, "mitsuba.exr")
        mi.Bitmap(image).write(mitsuba_exr)
        ref = np.array(mi.Bitmap(reference))[..., :3]
        images = {"caustic": np.array(mi.Bitmap(caustic_exr))[..., :3], "mitsuba": np.array(image)[..., :3]}
        errors = {who: compare(img, ref) for who, img in images.items()}
        samples = a.size * a.size * a.spp
        caustic_s = summary["seconds"]
        rel = {who: e["rel_mse"] for who, e in errors.items()}
        target = min(rel.values())
        row = {
            "scene": name, "spp": a.spp, "size": a.size, "adapter": summary["adapter"], "variant": a.variant,
            "caustic_s": caustic_s, "mitsuba_s": mitsuba_s,
            "caustic_samples_per_s": samples / caustic_s, "mitsuba_samples_per_s": samples / mitsuba_s,
            "caustic_rel_mse": rel["caustic"], "mitsuba_rel_mse": rel["mitsuba"],
            "caustic_s_to_target": caustic_s * rel["caustic"] / target,
            "mitsuba_s_to_target": mitsuba_s * rel["mitsuba"] / target,
            "caustic_mean_ratio": errors["caustic"].get("mean_ratio"),
            "mitsuba_mean_ratio": errors["mitsuba"].get("mean_ratio"),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    json.dump(rows, open(os.path.join(a.output, "results.json"), "w"), indent=1)
    print("\n| scene | spp | caustic s | Mitsuba s | caustic M samples/s | Mitsuba M samples/s | caustic relMSE | Mitsuba relMSE | s to equal error (caustic / Mitsuba) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scene']} | {r['spp']} | {r['caustic_s']:.2f} | {r['mitsuba_s']:.2f} | "
              f"{r['caustic_samples_per_s'] / 1e6:.3f} | {r['mitsuba_samples_per_s'] / 1e6:.3f} | "
              f"{r['caustic_rel_mse']:.3e} | {r['mitsuba_rel_mse']:.3e} | "
              f"{r['caustic_s_to_target']:.2f} / {r['mitsuba_s_to_target']:.2f} |")


if __name__ == "__main__":
    main()
