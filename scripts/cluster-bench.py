#!/usr/bin/env python3
"""One job's time on the embedded server and on the cluster (issue 19).

For each configuration (`embedded`, or N workers) starts the processes
(nats-server with JetStream on a temporary store, `caustic serve
--cluster`, N `caustic worker`s), renders a warm-up job (pipelines,
scene caches), then the measured job(s), and prints one JSON line each:
the wall time from POST to `done`, and the job's own elapsed time.

usage: scripts/cluster-bench.py CAUSTIC_BIN [--adapter cpu] [--size 256x256]
           [--spp 64] [--configs embedded,1,2,3] [--repeat 2] [--nats nats-server]
"""
import argparse, json, os, shutil, signal, socket, subprocess, sys, tempfile, time
import urllib.request

SCENE = os.path.join(os.path.dirname(__file__), "..", "scenes", "cornell_box.json")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http(method, url, body=None):
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(url, data=data, method=method,
                                 headers={"content-type": "application/json"})
    with urllib.request.urlopen(req, timeout=60) as r:
        return json.loads(r.read() or b"null")


def start_server(args, data, extra):
    p = subprocess.Popen([args.bin, "--adapter", args.adapter, "serve", "--addr", "127.0.0.1:0",
                          "--no-default-scene", "--no-oidn", "--data-dir", data] + extra,
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = p.stdout.readline()
    assert line.startswith("caustic is serving on "), line
    return p, line.split("serving on http://")[1].strip()


def metrics(base):
    with urllib.request.urlopen(base + "/metrics", timeout=10) as r:
        out = {}
        for line in r.read().decode().splitlines():
            if line and not line.startswith("#") and "{" not in line:
                name, value = line.split(" ")
                out[name] = float(value)
        return out


def render(base, settings):
    scene = json.load(open(SCENE))
    t = time.monotonic()
    job = http("POST", base + "/api/v1/jobs", {"scene": scene, "settings": settings})
    while job["state"] not in ("done", "failed", "cancelled"):
        time.sleep(0.02)
        job = http("GET", base + "/api/v1/jobs/" + job["id"])
    assert job["state"] == "done", job
    return time.monotonic() - t, job["elapsed_ms"] / 1e3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bin")
    ap.add_argument("--adapter", default="cpu")
    ap.add_argument("--size", default="256x256")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--integrator", default="megakernel")
    ap.add_argument("--configs", default="embedded,1,2,3")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--nats", default=shutil.which("nats-server") or "/usr/sbin/nats-server")
    args = ap.parse_args()
    w, h = map(int, args.size.split("x"))
    settings = {"width": w, "height": h, "spp": args.spp, "seed": 1,
                "integrator": args.integrator, "checkpoints": [], "stream_interval_ms": 250}
    warm = dict(settings, spp=max(1, args.spp // 16))
    for config in args.configs.split(","):
        procs, tmp = [], tempfile.mkdtemp()
        try:
            extra = []
            if config != "embedded":
                port = free_port()
                procs.append(subprocess.Popen([args.nats, "-js", "-a", "127.0.0.1", "-p", str(port),
                                               "-sd", tmp + "/nats"], stdout=subprocess.DEVNULL,
                                              stderr=subprocess.DEVNULL))
                time.sleep(0.5)
                url = f"nats://127.0.0.1:{port}"
                extra = ["--cluster", url]
            server, addr = start_server(args, tmp + "/data", extra)
            procs.append(server)
            if config != "embedded":
                for i in range(int(config)):
                    procs.append(subprocess.Popen(
                        [args.bin, "--adapter", args.adapter, "worker", "--cluster", url,
                         "--name", f"w{i}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            base = "http://" + addr
            render(base, warm)
            before = metrics(base)
            for r in range(args.repeat):
                wall, elapsed = render(base, settings)
                print(json.dumps({"config": config, "size": args.size, "spp": args.spp,
                                  "adapter": args.adapter, "integrator": args.integrator,
                                  "run": r, "wall_s": round(wall, 3), "job_elapsed_s": round(elapsed, 3)}),
                      flush=True)
            after = metrics(base)
            merges = after.get("caustic_cluster_merges_total", 0) - before.get("caustic_cluster_merges_total", 0)
            if merges:
                delta = lambda k: after[k] - before[k]
                print(json.dumps({"config": config, "size": args.size, "merges": merges,
                                  "accumulation_bytes_per_merge": round(delta("caustic_cluster_accumulation_bytes_total") / merges),
                                  "merge_ms_per_merge": round(1e3 * delta("caustic_cluster_merge_seconds_total") / merges, 3)}),
                      flush=True)
        finally:
            for p in reversed(procs):
                p.send_signal(signal.SIGKILL)
                p.wait()
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
