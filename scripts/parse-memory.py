#!/usr/bin/env python3
"""Parse memory per uploaded byte (docs/benchmarks.md, "Parse memory").

Starts `caustic serve` (the binary given, default target/release/caustic),
posts a native JSON scene of many quads and a GLB of random triangles, and
reports how far the server's resident memory rose until each 201 arrived:
parsing, validation and the BVH layout, with the body itself (which the
body budget counts besides). api::JSON_PARSE_FACTOR and BINARY_PARSE_FACTOR
are set above these figures.
"""
import json, random, struct, subprocess, sys, threading, time, urllib.request, uuid, tempfile

binary = sys.argv[1] if len(sys.argv) > 1 else "target/release/caustic"
PORT = 18181


def quads(n):
    shapes = [{"type": "quad", "corner": [(i % 1000) * 0.002, (i // 1000) * 0.002, -1.0],
               "edge_u": [0.001, 0, 0], "edge_v": [0, 0.001, 0], "material": "white"} for i in range(n)]
    return json.dumps({"camera": {"position": [0, 1, 3.4], "look_at": [0, 1, 0], "vfov": 40},
                       "materials": {"white": {"type": "diffuse", "albedo": [0.7, 0.7, 0.7]}},
                       "shapes": shapes})


def glb(triangles):
    rng = random.Random(1)
    pos = b"".join(struct.pack("<3f", rng.random(), rng.random(), rng.random()) for _ in range(triangles * 3))
    idx = b"".join(struct.pack("<I", i) for i in range(triangles * 3))
    blob = pos + idx
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
           "buffers": [{"byteLength": len(blob)}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                           {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx)}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": triangles * 3, "type": "VEC3",
                          "min": [0, 0, 0], "max": [1, 1, 1]},
                         {"bufferView": 1, "componentType": 5125, "count": triangles * 3, "type": "SCALAR"}]}
    text = json.dumps(doc).encode()
    text += b" " * ((4 - len(text) % 4) % 4)
    return (struct.pack("<III", 0x46546C67, 2, 28 + len(text) + len(blob))
            + struct.pack("<II", len(text), 0x4E4F534A) + text
            + struct.pack("<II", len(blob), 0x004E4942) + blob)


server = None


def start():
    """A fresh server for each measurement: no earlier job renders meanwhile."""
    global server
    server = subprocess.Popen([binary, "serve", "--addr", f"127.0.0.1:{PORT}", "--no-default-scene",
                               "--no-oidn", "--data-dir", tempfile.mkdtemp(), "--max-parse-mb", "16384"],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    server.stdout.readline()
    time.sleep(3)


def rss():
    for line in open(f"/proc/{server.pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024


def measure(label, body, content_type):
    start()
    base, peak, done = rss(), [0], [False]

    def sample():
        while not done[0]:
            peak[0] = max(peak[0], rss())
            time.sleep(0.005)

    sampler = threading.Thread(target=sample)
    sampler.start()
    request = urllib.request.Request(f"http://127.0.0.1:{PORT}/api/v1/jobs", data=body,
                                     headers={"content-type": content_type})
    try:
        status = urllib.request.urlopen(request).status
    except urllib.error.HTTPError as e:
        status = f"{e.code} {e.read()[:160]}"
    done[0] = True
    sampler.join()
    grown = peak[0] - base
    print(f"{label}: {len(body) / 2**20:.1f} MiB posted, status {status}, "
          f"resident memory +{grown / 2**20:.0f} MiB, {grown / len(body):.1f} bytes a byte")
    server.kill()
    server.wait()


try:
    measure("native JSON, 150k quads", b'{"scene": ' + quads(150_000).encode() + b"}", "application/json")
    boundary = uuid.uuid4().hex
    part = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"scene\"; filename=\"s.glb\"\r\n"
            "Content-Type: application/octet-stream\r\n\r\n").encode() + glb(400_000) + f"\r\n--{boundary}--\r\n".encode()
    measure("GLB, 400k random triangles", part, f"multipart/form-data; boundary={boundary}")
finally:
    if server:
        server.kill()
