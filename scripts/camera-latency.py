#!/usr/bin/env python3
"""Camera change to the new view's first tile, and views per second while
dragging (issue 24), measured against a running `caustic serve`.

    scripts/camera-latency.py http://127.0.0.1:8080 scenes/cornell_box.json 1920 1080

Submits the scene at the size given, waits until it renders, then moves
the camera (PATCH /api/v1/jobs/{id}) ten times, a second apart, timing
each move to the first tile whose header counts it; then "drags" for three seconds, a
move every 16 ms, and counts the distinct new views whose tiles arrive.
The client asks for flow control (CAMERA_WINDOW bytes unacknowledged,
default 256 KiB; 0 turns it off) and acknowledges every tile. Standard
library only (a minimal WebSocket client): it runs on the device machine
as it is.
"""

import base64
import http.client
import json
import math
import os
import socket
import struct
import sys
import time
import urllib.parse


def request(base, method, path, body=None):
    u = urllib.parse.urlparse(base)
    c = http.client.HTTPConnection(u.hostname, u.port, timeout=30)
    data = json.dumps(body).encode() if body is not None else None
    c.request(method, path, body=data, headers={"Content-Type": "application/json"})
    r = c.getresponse()
    text = r.read()
    if r.status >= 300:
        raise SystemExit(f"{method} {path}: {r.status} {text[:300]!r}")
    return json.loads(text) if text else None


class WebSocket:
    """Reads a server's unmasked frames; sends nothing but the handshake."""

    def __init__(self, base, path):
        u = urllib.parse.urlparse(base)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=30)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (f"GET {path} HTTP/1.1\r\nHost: {u.netloc}\r\nUpgrade: websocket\r\n"
             f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
             "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        self.buf = b""
        self.received = 0
        while b"\r\n\r\n" not in self.buf:
            self.buf += self.sock.recv(65536)
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise SystemExit(f"no WebSocket: {head[:200]!r}")

    def send_text(self, text):
        """One masked text frame (clients mask what they send)."""
        payload = text.encode()
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def _frame(self):
        """(opcode, payload) of a whole frame at the buffer's head, or None."""
        if len(self.buf) < 2:
            return None
        n, at = self.buf[1] & 0x7F, 2
        if n == 126:
            if len(self.buf) < 4:
                return None
            n, at = struct.unpack(">H", self.buf[2:4])[0], 4
        elif n == 127:
            if len(self.buf) < 10:
                return None
            n, at = struct.unpack(">Q", self.buf[2:10])[0], 10
        if len(self.buf) < at + n:
            return None
        op, payload = self.buf[0] & 0x0F, self.buf[at:at + n]
        self.buf = self.buf[at + n:]
        return op, payload

    def tile_header(self, wait=True):
        """The header of the next tile (text events skipped); None when
        `wait` is off and no whole tile has arrived."""
        self.sock.settimeout(30 if wait else 0.002)
        while True:
            frame = self._frame()
            if frame is None:
                try:
                    chunk = self.sock.recv(1 << 20)
                except (socket.timeout, BlockingIOError):
                    return None
                if not chunk:
                    raise EOFError
                self.buf += chunk
                continue
            op, payload = frame
            if op == 8:
                raise EOFError
            if op == 2:
                # Flow control: acknowledge every tile's bytes.
                self.received += len(payload)
                self.send_text(json.dumps({"type": "ack", "bytes": self.received}))
                n = struct.unpack("<I", payload[:4])[0]
                return json.loads(payload[4:4 + n])


def orbited(camera, yaw):
    t = camera["look_at"]
    off = [p - q for p, q in zip(camera["position"], t)]
    r = math.sqrt(sum(x * x for x in off))
    y0 = math.atan2(off[0], off[2]) + yaw
    pitch = math.asin(off[1] / r)
    pos = [t[0] + r * math.cos(pitch) * math.sin(y0), t[1] + r * math.sin(pitch),
           t[2] + r * math.cos(pitch) * math.cos(y0)]
    return dict(camera, position=pos, up=[0, 1, 0], focus_distance=r)


def main():
    base, scene_path, width, height = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    scene = json.load(open(scene_path))
    job = request(base, "POST", "/api/v1/jobs", {"scene": scene, "settings": {
        "width": width, "height": height, "spp": 1 << 20, "stream_interval_ms": 16}})
    jid = job["id"]
    while request(base, "GET", f"/api/v1/jobs/{jid}")["spp_done"] < 4:
        time.sleep(0.05)
    camera = request(base, "GET", f"/api/v1/jobs/{jid}")["camera"]
    window = os.environ.get("CAMERA_WINDOW", "262144")
    ws = WebSocket(base, f"/api/v1/jobs/{jid}/stream?window={window}")
    moves, latencies = 0, []
    for i in range(10):
        t0 = time.perf_counter()
        request(base, "PATCH", f"/api/v1/jobs/{jid}", {"camera": orbited(camera, 0.05 * (i + 1))})
        moves += 1
        while ws.tile_header()["camera"] < moves:
            pass
        latencies.append((time.perf_counter() - t0) * 1e3)
        # Past the server's rest time (its deferred checkpoint done): each
        # move is timed alone.
        time.sleep(1.0)
    latencies.sort()
    print(f"{width}x{height}: camera change to first tile of the new view: "
          f"median {latencies[5]:.1f} ms, min {latencies[0]:.1f}, max {latencies[-1]:.1f} (10 moves)")
    # Dragging: a move every 16 ms for 3 s; views whose tiles arrive.
    seen, start, sent = set(), time.perf_counter(), 0
    while time.perf_counter() - start < 3.0:
        request(base, "PATCH", f"/api/v1/jobs/{jid}", {"camera": orbited(camera, 0.01 * sent)})
        sent += 1
        deadline = time.perf_counter() + 0.016
        while time.perf_counter() < deadline:
            header = ws.tile_header(wait=False)
            if header is not None and header["camera"] > moves:
                seen.add(header["camera"])
    print(f"{width}x{height}: while dragging ({sent} moves in 3 s): {len(seen) / 3.0:.1f} new views/s reached the viewer")
    request(base, "DELETE", f"/api/v1/jobs/{jid}")


if __name__ == "__main__":
    main()
