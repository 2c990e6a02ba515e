"""The client against a live server (CAUSTIC_SERVER; `cargo test --test
clients` starts one on lavapipe and runs these)."""

import json
import os
import pathlib
import sys
import tempfile
import unittest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from caustic_client import ApiError, Client  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[3]
SCENE = json.loads((REPO / "scenes" / "cornell_box.json").read_text())
SMALL = {"width": 16, "height": 16, "spp": 4}


class ClientTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        server = os.environ.get("CAUSTIC_SERVER")
        if not server:
            raise RuntimeError("CAUSTIC_SERVER names the server to test against")
        cls.client = Client(server, token=os.environ.get("CAUSTIC_TOKEN"), timeout=60)

    def test_submit_wait_download_and_stream_a_finished_job(self):
        job = self.client.submit(SCENE, settings=SMALL)
        self.assertEqual((job.width, job.height, job.spp_target), (16, 16, 4))
        done = self.client.wait(job.id, timeout=120)
        self.assertEqual(done.state, "done", done.error)
        self.assertEqual(done.spp_done, 4)
        self.assertIn(job.id, [j.id for j in self.client.list()])
        with tempfile.TemporaryDirectory() as d:
            png, exr = pathlib.Path(d, "out.png"), pathlib.Path(d, "out.exr")
            self.client.download(job.id, png)
            self.client.download(job.id, exr)
            self.assertTrue(png.read_bytes().startswith(b"\x89PNG"))
            self.assertTrue(exr.read_bytes().startswith(b"\x76\x2f\x31\x01"))
        # A finished job's socket sends its state and every tile, then closes.
        kinds, covered = set(), 0
        for event in self.client.stream(job.id):
            kinds.add(event.kind)
            if event.tile:
                self.assertTrue(event.tile.png.startswith(b"\x89PNG"))
                self.assertEqual(event.tile.spp, 4)
                covered += event.tile.w * event.tile.h
        self.assertIn("state", kinds)
        self.assertEqual(covered, 16 * 16)

    def test_a_glb_goes_up_as_multipart(self):
        glb = REPO / "tests" / "data" / "gltf" / "BoxTextured" / "BoxTextured.glb"
        job = self.client.submit(glb, settings=SMALL)
        self.assertEqual(job.scene_format, "gltf")
        self.assertEqual(self.client.wait(job.id, timeout=120).state, "done")

    def test_cancel_keeps_the_job_and_delete_removes_it(self):
        job = self.client.submit(SCENE, settings={"width": 16, "height": 16, "spp": 1000000})
        cancelled = self.client.cancel(job.id)
        self.assertEqual(cancelled.state, "cancelled")
        self.assertEqual(self.client.get(job.id).state, "cancelled")
        self.client.delete(job.id)
        with self.assertRaises(ApiError) as gone:
            self.client.get(job.id)
        self.assertEqual(gone.exception.status, 404)

    def test_errors_carry_status_code_and_field(self):
        with self.assertRaises(ApiError) as bad:
            self.client.submit(SCENE, settings={"width": 0})
        self.assertEqual((bad.exception.status, bad.exception.field), (422, "settings.width"))
        with self.assertRaises(ApiError) as unknown:
            self.client.cancel("no-such-job")
        self.assertEqual(unknown.exception.status, 404)


if __name__ == "__main__":
    unittest.main()
