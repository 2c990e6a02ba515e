#!/usr/bin/env python3
"""The fleet simulator's figures (issue 37; docs/cluster.md, "The fleet
simulator"): one front end (`caustic serve --cluster`) and M workers on
simulated GPUs of RATE pixel-samples per second (`caustic worker --simulate
M --simulate-rate RATE`) render one job while a viewer watches its stream.
Prints one JSON line per M: scaling efficiency (the ideal time at M x RATE
against POST to done), the front end's merges, merge lag and CPU per GPU,
the accumulation bytes per second per GPU, frames reaching the viewer, and
the largest difference of sampled pixels to the one-sample render the
simulated films replay (the image check).

usage: scripts/fleet-bench.py CAUSTIC_BIN [--adapter cpu] [--size 1920x1080]
           [--spp 4096] [--rate 2e8] [--workers 8,64,256] [--nats nats-server]
           [--jobs 1] [--no-viewer]

With --jobs J, J jobs of the same settings are submitted at once (the
viewer watches the first) and the time is POST of the first to done of the
last: `--jobs 50 --size 512x512 --spp 64 --workers 1,2,4,8` measures how
many small jobs scale over the workers.
"""
import argparse, json, os, shutil, signal, subprocess, sys, tempfile, threading, time
import urllib.request

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "clients", "python"))
from caustic_client import Client  # noqa: E402

SCENE = os.path.join(os.path.dirname(__file__), "..", "scenes", "cornell_box.json")


def free_port():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(binary, adapter, data, extra):
    p = subprocess.Popen([binary, "--adapter", adapter, "serve", "--addr", "127.0.0.1:0",
                          "--no-default-scene", "--no-oidn", "--data-dir", data] + extra,
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = p.stdout.readline()
    assert line.startswith("caustic is serving on "), line
    return p, "http://" + line.split("serving on http://")[1].strip()


def metrics(base):
    with urllib.request.urlopen(base + "/metrics", timeout=10) as r:
        out = {}
        for line in r.read().decode().splitlines():
            if line and not line.startswith("#") and "{" not in line:
                name, value = line.split(" ")
                out[name] = float(value)
        return out


def cpu_seconds(pid):
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pixels(client, job, points):
    out = []
    for x, y in points:
        out.append(client._json("GET", f"/jobs/{job}/pixel?x={x}&y={y}")["rgb"])
    return out


def watch(client, job, seen):
    try:
        for event in client.stream(job):
            if event.kind == "tile":
                seen["tiles"] += 1
                seen["frames"].add(event.tile.seq)
            elif event.kind == "progress":
                seen["progress"] += 1
    except Exception as e:  # the socket closes at the end
        seen["error"] = str(e)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bin")
    ap.add_argument("--adapter", default="cpu")
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--spp", type=int, default=4096)
    ap.add_argument("--rate", type=float, default=2e8)
    ap.add_argument("--workers", default="8,64,256")
    ap.add_argument("--nats", default=shutil.which("nats-server") or "/usr/sbin/nats-server")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--front-end-args", default="", help="more `serve` flags, space-separated")
    ap.add_argument("--no-viewer", action="store_true")
    args = ap.parse_args()
    w, h = map(int, args.size.split("x"))
    scene = json.load(open(SCENE))
    settings = {"width": w, "height": h, "spp": args.spp, "seed": 1, "integrator": "megakernel",
                "checkpoints": [], "stream_interval_ms": 250}
    # The image the simulated films replay: sample 0 of the same job.
    tmp = tempfile.mkdtemp()
    embedded, base = start_server(args.bin, args.adapter, tmp + "/one", [])
    points = [(int(w * fx), int(h * fy)) for fx in (0.1, 0.37, 0.5, 0.81) for fy in (0.2, 0.5, 0.77)]
    try:
        c = Client(base)
        one = c.submit(scene, settings=dict(settings, spp=1))
        c.wait(one.id, timeout=300)
        reference = pixels(c, one.id, points)
    finally:
        embedded.send_signal(signal.SIGKILL)
        embedded.wait()
    for m in [int(x) for x in args.workers.split(",")]:
        procs = []
        try:
            port = free_port()
            procs.append(subprocess.Popen([args.nats, "-js", "-a", "127.0.0.1", "-p", str(port),
                                           "-sd", f"{tmp}/nats{m}"], stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
            time.sleep(0.5)
            url = f"nats://127.0.0.1:{port}"
            front, base = start_server(args.bin, args.adapter, f"{tmp}/data{m}",
                                       ["--cluster", url] + args.front_end_args.split())
            procs.append(front)
            procs.append(subprocess.Popen(
                [args.bin, "--adapter", args.adapter, "worker", "--cluster", url, "--name", "sim",
                 "--simulate", str(m), "--simulate-rate", str(args.rate)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            c = Client(base)
            # A short job first: every simulated worker connects and the
            # replay of this size is rendered.
            warm = c.submit(scene, settings=dict(settings, spp=max(1, m // 4)))
            c.wait(warm.id, timeout=300)
            time.sleep(2)
            before, cpu0 = metrics(base), cpu_seconds(front.pid)
            t = time.monotonic()
            jobs = [c.submit(scene, settings=settings) for _ in range(args.jobs)]
            job = jobs[0]
            seen = {"tiles": 0, "frames": set(), "progress": 0}
            viewer = None
            if not args.no_viewer:
                viewer = threading.Thread(target=watch, args=(c, job.id, seen), daemon=True)
                viewer.start()
            for j in jobs:
                done = c.wait(j.id, timeout=900, interval=0.05)
                if done.state != "done":
                    break
            wall = time.monotonic() - t
            cpu = cpu_seconds(front.pid) - cpu0
            after = metrics(base)
            if viewer:
                viewer.join(timeout=30)
            d = lambda k: after.get(k, 0) - before.get(k, 0)
            merges = d("caustic_cluster_merges_total")
            ideal = args.jobs * args.spp * w * h / (m * args.rate)
            got = pixels(c, job.id, points)
            worst = max(abs(a - b) / max(abs(b), 1e-3)
                        for p, q in zip(got, reference) for a, b in zip(p, q))
            print(json.dumps({
                "workers": m, "jobs": args.jobs, "size": args.size, "spp": args.spp, "rate": args.rate,
                "state": done.state, "wall_s": round(wall, 3), "ideal_s": round(ideal, 3),
                "efficiency": round(ideal / wall, 3), "merges": merges,
                "merge_lag_ms": round(1e3 * d("caustic_cluster_merge_lag_seconds_total") / max(merges, 1), 1),
                "merge_ms": round(1e3 * d("caustic_cluster_merge_seconds_total") / max(merges, 1), 1),
                "bytes_per_s_per_gpu": round(d("caustic_cluster_accumulation_bytes_total") / wall / m),
                "front_end_cpu_s": round(cpu, 2), "front_end_cores_per_gpu": round(cpu / wall / m, 4),
                "viewer_frames": len(seen["frames"]), "viewer_progress": seen["progress"],
                "reissued": d("caustic_cluster_reissued_total"),
                "max_rel_diff_to_replayed_sample": worst}), flush=True)
        finally:
            for p in reversed(procs):
                p.send_signal(signal.SIGKILL)
                p.wait()
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
