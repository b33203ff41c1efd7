"""MediaPipe detection: the 33 → 15 mapping, and that nothing is ever downloaded."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import require_module

from mocanet_anim import skeleton
from mocanet_anim.pose.detect import MEDIAPIPE_INDEX, PoseDetector, landmarks_to_canonical


def test_mapping_of_the_33_landmarks():
    pts = np.arange(33 * 2, dtype=float).reshape(33, 2)
    vis = np.linspace(0.0, 1.0, 33)
    out, conf = landmarks_to_canonical(pts, vis)
    assert out.shape == (15, 2) and conf.shape == (15,)
    # MediaPipe: 11/12 left/right shoulder, 15/16 wrists, 23/24 hips, 27/28 ankles (person's sides)
    assert np.array_equal(out[skeleton.R_SHOULDER], pts[12]) and np.array_equal(out[skeleton.L_WRIST], pts[15])
    assert np.array_equal(out[skeleton.R_ANKLE], pts[28]) and np.array_equal(out[skeleton.L_KNEE], pts[25])
    assert np.allclose(out[skeleton.NECK], (pts[11] + pts[12]) / 2)
    assert np.allclose(out[skeleton.MID_HIP], (pts[23] + pts[24]) / 2)
    assert conf[skeleton.NECK] == min(vis[11], vis[12]) and conf[skeleton.MID_HIP] == min(vis[23], vis[24])
    assert conf[skeleton.NOSE] == vis[0]
    assert len(MEDIAPIPE_INDEX) == skeleton.NUM_JOINTS


@pytest.mark.parametrize("backend", ["onnx", "mediapipe"])
def test_detector_finds_the_rendered_person(walk_clip, backend):
    require_module("onnxruntime" if backend == "onnx" else "mediapipe")
    with PoseDetector(backend=backend) as det:
        results = [det.process(f) for f in walk_clip.frames[:10]]
    assert all(r is not None for r in results)
    pts, vis = results[5]
    assert pts.shape == (33, 2) and vis.shape == (33,) and np.all((vis >= 0) & (vis <= 1))


@pytest.mark.parametrize("backend", ["onnx", "mediapipe"])
def test_no_download_with_sockets_blocked(tmp_path, walk_clip, backend):
    """In a fresh process where every socket and urlopen raises, extract still works (either backend)."""
    mediapipe = require_module("mediapipe") if backend == "mediapipe" else None
    out = tmp_path / "t.npz"
    code = f"""
import socket, urllib.request, sys
def blocked(*a, **k):
    raise OSError("network access blocked by the test")
socket.socket.connect = blocked
socket.socket.connect_ex = blocked
socket.create_connection = blocked
socket.getaddrinfo = blocked
urllib.request.urlopen = blocked
from mocanet_anim.cli import main
try:
    main(["extract", {str(walk_clip.path)!r}, "-o", {str(out)!r}, "--json"])
except SystemExit as e:
    sys.exit(e.code)
"""
    env = {**os.environ, "MOCANET_POSE_BACKEND": backend}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["frames_detected"] == 40
    if mediapipe is None:
        return  # the ONNX backend: its models ship in the package
    models = Path(mediapipe.__file__).parent / "modules"
    assert (models / "pose_landmark" / "pose_landmark_full.tflite").is_file()
    assert not (models / "pose_landmark" / "pose_landmark_heavy.tflite").exists()  # nothing was fetched
