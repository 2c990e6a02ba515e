"""A typed client of the caustic render server (its OpenAPI document,
GET /api/v1/openapi.json, is the contract): submit, wait, stream,
download, cancel and delete jobs. Standard library only."""

from __future__ import annotations

import json
import mimetypes
import os
import time
import urllib.error
import urllib.parse
import urllib.request
import uuid
from dataclasses import dataclass, field
from typing import Any, Dict, Iterator, List, Optional, Union

from ._ws import WebSocket

__all__ = ["Client", "Job", "Event", "Tile", "ApiError", "TERMINAL_STATES"]

#: States after which a job changes no more.
TERMINAL_STATES = ("done", "failed", "cancelled")


class ApiError(Exception):
    """An error answer: the HTTP status and the body's code, message and field."""

    def __init__(self, status: int, code: str, message: str, field: Optional[str] = None):
        super().__init__(f"{status} {code}: {message}" + (f" (field {field})" if field else ""))
        self.status, self.code, self.message, self.field = status, code, message, field


@dataclass
class Job:
    """JobInfo of the API document (the keys a client acts on are fields;
    the whole answer is in `raw`)."""

    id: str
    state: str
    width: int
    height: int
    spp_done: int
    spp_target: int
    elapsed_ms: int
    samples_per_second: float
    scene_format: str
    error: Optional[str]
    warnings: List[Dict[str, Any]]
    settings: Dict[str, Any]
    raw: Dict[str, Any] = field(repr=False)

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "Job":
        return cls(
            id=j["id"], state=j["state"], width=j["width"], height=j["height"],
            spp_done=j["spp_done"], spp_target=j["spp_target"], elapsed_ms=j["elapsed_ms"],
            samples_per_second=j["samples_per_second"], scene_format=j["scene_format"],
            error=j.get("error"), warnings=j.get("warnings", []), settings=j.get("settings", {}),
            raw=j,
        )

    @property
    def ended(self) -> bool:
        return self.state in TERMINAL_STATES


@dataclass
class Tile:
    """A binary stream message: where the PNG goes and which frame it is of."""

    x: int
    y: int
    w: int
    h: int
    spp: int
    seq: int
    denoised: bool
    header: Dict[str, Any]
    png: bytes


@dataclass
class Event:
    """A stream message: `kind` is progress, state, checkpoint, error (JSON
    events, in `data`) or tile (in `tile`)."""

    kind: str
    data: Dict[str, Any]
    tile: Optional[Tile] = None


class Client:
    def __init__(self, server: str = "http://127.0.0.1:8080", token: Optional[str] = None,
                 timeout: float = 30.0):
        self.base = server.rstrip("/")
        self.token = token
        self.timeout = timeout

    # -- HTTP --

    def _request(self, method: str, path: str, body: Optional[bytes] = None,
                 content_type: Optional[str] = None) -> tuple:
        request = urllib.request.Request(self.base + "/api/v1" + path, data=body, method=method)
        if content_type:
            request.add_header("Content-Type", content_type)
        if self.token:
            request.add_header("Authorization", f"Bearer {self.token}")
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            raw = e.read()
            try:
                detail = json.loads(raw)["error"]
            except (ValueError, KeyError, TypeError):
                detail = {"code": "unknown", "message": raw.decode("utf-8", "replace")}
            raise ApiError(e.code, detail.get("code", ""), detail.get("message", ""),
                           detail.get("field")) from None

    def _json(self, method: str, path: str, **kw) -> Any:
        _, raw = self._request(method, path, **kw)
        return json.loads(raw)

    # -- Operations --

    def list(self) -> List[Job]:
        return [Job.from_json(j) for j in self._json("GET", "/jobs")]

    def get(self, job_id: str) -> Job:
        return Job.from_json(self._json("GET", f"/jobs/{_quote(job_id)}"))

    def submit(self, scene: Union[str, os.PathLike, Dict[str, Any]],
               settings: Optional[Dict[str, Any]] = None,
               files: Optional[Dict[str, Union[str, os.PathLike]]] = None) -> Job:
        """A scene as a dict (sent as JSON) or a file path (sent as multipart
        with `files`: {relative name: path}, a .gltf's buffers and images)."""
        if isinstance(scene, dict):
            body = json.dumps({"scene": scene, "settings": settings or {}}).encode()
            return Job.from_json(self._json("POST", "/jobs", body=body,
                                            content_type="application/json"))
        parts = [("scene", os.path.basename(os.fspath(scene)), _read(scene)),
                 ("settings", None, json.dumps(settings or {}).encode())]
        for name, path in (files or {}).items():
            parts.append((name, name, _read(path)))
        body, content_type = _multipart(parts)
        return Job.from_json(self._json("POST", "/jobs", body=body, content_type=content_type))

    def cancel(self, job_id: str) -> Job:
        """Cancels a queued or running job; it stays listed with its image so far."""
        return Job.from_json(self._json("POST", f"/jobs/{_quote(job_id)}/cancel"))

    def delete(self, job_id: str) -> None:
        """Removes the job and its files (cancelled first if it runs)."""
        self._request("DELETE", f"/jobs/{_quote(job_id)}")

    def image(self, job_id: str, kind: str = "png", denoised: bool = False) -> bytes:
        query = "?denoised=true" if denoised else ""
        return self._request("GET", f"/jobs/{_quote(job_id)}/image.{kind}{query}")[1]

    def download(self, job_id: str, path: Union[str, os.PathLike], denoised: bool = False) -> None:
        kind = "exr" if os.fspath(path).lower().endswith(".exr") else "png"
        with open(path, "wb") as f:
            f.write(self.image(job_id, kind, denoised))

    def wait(self, job_id: str, timeout: Optional[float] = None, interval: float = 0.5) -> Job:
        """Polls until the job ends; returns it whatever its end (see `state`)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            job = self.get(job_id)
            if job.ended:
                return job
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"job {job_id} is still {job.state} after {timeout} s")
            time.sleep(interval)

    def stream(self, job_id: str, view: Optional[Dict[str, str]] = None) -> Iterator[Event]:
        """The job's WebSocket: JSON events and tiles until the server closes
        it (a finished job's socket closes once its tiles are sent)."""
        query = dict(view or {})
        if self.token:
            query["token"] = self.token
        url = self.base.replace("http", "ws", 1) + f"/api/v1/jobs/{_quote(job_id)}/stream"
        if query:
            url += "?" + urllib.parse.urlencode(query)
        with WebSocket.connect(url, timeout=self.timeout) as ws:
            for kind, payload in ws.messages():
                if kind == "text":
                    data = json.loads(payload)
                    yield Event(kind=data.get("type", "unknown"), data=data)
                else:
                    yield Event(kind="tile", data={}, tile=_tile(payload))


def _tile(payload: bytes) -> Tile:
    n = int.from_bytes(payload[:4], "little")
    header = json.loads(payload[4:4 + n])
    return Tile(x=header["x"], y=header["y"], w=header["w"], h=header["h"], spp=header["spp"],
                seq=header["seq"], denoised=header["denoised"], header=header,
                png=payload[4 + n:])


def _quote(s: str) -> str:
    return urllib.parse.quote(s, safe="")


def _read(path: Union[str, os.PathLike]) -> bytes:
    with open(path, "rb") as f:
        return f.read()


def _multipart(parts) -> tuple:
    boundary = uuid.uuid4().hex
    out = bytearray()
    for name, filename, data in parts:
        out += f"--{boundary}\r\n".encode()
        disposition = f'form-data; name="{name}"'
        if filename:
            disposition += f'; filename="{filename}"'
        out += f"Content-Disposition: {disposition}\r\n".encode()
        kind = (mimetypes.guess_type(filename)[0] if filename else None) or "application/octet-stream"
        out += f"Content-Type: {kind}\r\n\r\n".encode()
        out += data + b"\r\n"
    out += f"--{boundary}--\r\n".encode()
    return bytes(out), f"multipart/form-data; boundary={boundary}"
