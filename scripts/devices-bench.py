#!/usr/bin/env python3
"""One server over several GPUs of a host (issue 25): job times by `--adapters`.

For each configuration (`one`: no --adapters, the one-device path; else
the --adapters value, e.g. `0`, `0,1`, `0,1,2,3`, `0,0` for two devices on
one GPU) starts `caustic serve`, renders a warm-up job, then: one
WIDTHxHEIGHT job of SPP samples on the default scene and, with --glb, on
that model; then JOBS small jobs at once. Prints one JSON line per
measurement: wall time from POST to `done`, the job's own elapsed time,
each adapter's samples/s (/readyz) and the mean merge time per unit (the
server's log). Scaling efficiency is t(one) / (N * t(N)) from these lines.

usage: scripts/devices-bench.py CAUSTIC_BIN [--configs "one;0;0,1"] [--size 1920x1080]
           [--spp 4096] [--glb MODEL.glb] [--glb-spp 4096] [--jobs 8] [--small 512x512x256]
"""
import argparse, json, os, re, subprocess, tempfile, time, uuid
import urllib.request

SCENE = os.path.join(os.path.dirname(__file__), "..", "scenes", "cornell_box.json")


def http(method, url, body=None, headers=None):
    req = urllib.request.Request(url, data=body, method=method,
                                 headers=headers or {"content-type": "application/json"})
    with urllib.request.urlopen(req, timeout=120) as r:
        return json.loads(r.read() or b"null")


def submit_json(base, settings):
    body = json.dumps({"scene": json.load(open(SCENE)), "settings": settings}).encode()
    return http("POST", base + "/api/v1/jobs", body)


def submit_glb(base, path, settings):
    boundary = uuid.uuid4().hex
    parts = [
        (f'--{boundary}\r\nContent-Disposition: form-data; name="scene"; filename="{os.path.basename(path)}"\r\n'
         "Content-Type: model/gltf-binary\r\n\r\n").encode() + open(path, "rb").read() + b"\r\n",
        (f'--{boundary}\r\nContent-Disposition: form-data; name="settings"\r\n'
         "Content-Type: application/json\r\n\r\n" + json.dumps(settings) + "\r\n").encode(),
    ]
    body = b"".join(parts) + f"--{boundary}--\r\n".encode()
    return http("POST", base + "/api/v1/jobs", body,
                {"content-type": f"multipart/form-data; boundary={boundary}"})


def wait_done(base, jobs):
    left = {j["id"] for j in jobs}
    while left:
        time.sleep(0.05)
        for id in list(left):
            job = http("GET", base + "/api/v1/jobs/" + id)
            assert job["state"] not in ("failed", "cancelled"), job
            if job["state"] == "done":
                left.discard(id)
                yield job


def measure(base, submit, count=1):
    t = time.monotonic()
    jobs = [submit() for _ in range(count)]
    done = list(wait_done(base, jobs))
    return time.monotonic() - t, max(j["elapsed_ms"] for j in done) / 1e3


def main():
    p = argparse.ArgumentParser()
    p.add_argument("bin")
    p.add_argument("--configs", default="one", help="`;`-separated")
    p.add_argument("--adapter", default="gpu", help="the one-device path's --adapter")
    p.add_argument("--size", default="1920x1080")
    p.add_argument("--spp", type=int, default=4096)
    p.add_argument("--glb")
    p.add_argument("--glb-spp", type=int, default=4096)
    p.add_argument("--jobs", type=int, default=8)
    p.add_argument("--small", default="512x512x256", help="the small jobs' WIDTHxHEIGHTxSPP")
    args = p.parse_args()
    width, height = map(int, args.size.split("x"))
    for config in args.configs.split(";"):
        extra = [] if config == "one" else ["--adapters", config]
        data = tempfile.mkdtemp()
        log = open(os.path.join(data, "serve.log"), "w")
        server = subprocess.Popen([args.bin, "--adapter", args.adapter, "serve", "--addr", "127.0.0.1:0",
                                   "--no-default-scene", "--no-oidn", "--data-dir", data,
                                   "--max-running", str(max(4, args.jobs))] + extra,
                                  stdout=subprocess.PIPE, stderr=log, text=True)
        line = server.stdout.readline()
        assert line.startswith("caustic is serving on "), line
        base = "http://" + line.split("serving on http://")[1].strip()
        settings = {"width": width, "height": height, "spp": args.spp, "checkpoints": []}
        measure(base, lambda: submit_json(base, dict(settings, spp=16)))
        runs = [("default scene", lambda: submit_json(base, settings), 1)]
        if args.glb:
            glb_settings = dict(settings, spp=args.glb_spp)
            measure(base, lambda: submit_glb(base, args.glb, dict(glb_settings, spp=4)))
            runs.append((os.path.basename(args.glb), lambda: submit_glb(base, args.glb, glb_settings), 1))
        sw, sh, sspp = map(int, args.small.split("x"))
        small = {"width": sw, "height": sh, "spp": sspp, "checkpoints": []}
        runs.append((f"{args.jobs} jobs of {args.small} at once",
                     lambda: submit_json(base, small), args.jobs))
        for name, submit, count in runs:
            wall, elapsed = measure(base, submit, count)
            ready = http("GET", base + "/readyz")
            print(json.dumps({
                "adapters": config, "run": name, "wall_s": round(wall, 3), "job_s": round(elapsed, 3),
                "adapter_samples_per_second": [round(a["samples_per_second"]) for a in ready["adapters"]],
                "device": ready["adapter"],
            }), flush=True)
        server.terminate()
        server.wait()
        log.close()
        merges = [float(m) for m in re.findall(r"merge_ms_per_unit=([0-9.]+)",
                                                open(os.path.join(data, "serve.log")).read())]
        if merges:
            print(json.dumps({"adapters": config, "merge_ms_per_unit": [round(m, 2) for m in merges]}),
                  flush=True)


if __name__ == "__main__":
    main()
