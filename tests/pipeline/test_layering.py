"""The export path's layering: the pipeline, the API and the motion stages load nothing from
``mocanet_anim.train``; the motion stages (and the pipeline and API on import) load no torch."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

MOTION = ("repairs", "world", "feet", "smoothing", "quality")


def _loaded(module: str) -> list[str]:
    """The modules importing ``module`` loads, in a fresh interpreter."""
    code = f"import json, sys, {module}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


@pytest.mark.parametrize(
    "module",
    [
        "mocanet_anim.pipeline",
        "mocanet_anim.api",
        "mocanet_anim.model.infer",
        "mocanet_anim.model.lifter",
        "mocanet_anim.motion",
        *(f"mocanet_anim.motion.{m}" for m in MOTION),
    ],
)
def test_the_export_path_loads_no_training_code_and_no_torch(module):
    loaded = _loaded(module)
    assert not [m for m in loaded if m == "mocanet_anim.train" or m.startswith("mocanet_anim.train.")]
    assert "torch" not in loaded


@pytest.mark.parametrize("module", [f"mocanet_anim.motion.{m}" for m in MOTION])
def test_motion_stages_stay_below_the_formats_and_the_model(module):
    loaded = _loaded(module)
    above = (
        "mocanet_anim.formats",
        "mocanet_anim.model",
        "mocanet_anim.pipeline",
        "mocanet_anim.api",
        "mocanet_anim.cli",
    )
    assert not [m for m in loaded if m.startswith(above)]


def test_running_the_pipeline_loads_no_training_code(tmp_path):
    code = (
        "import sys, numpy as np\n"
        "from _helpers import make_raw_model\n"
        "from mocanet_anim import render\n"
        "from mocanet_anim.pipeline import run_pipeline\n"
        "from mocanet_anim.rigs import load_rig\n"
        "from mocanet_anim.types import PoseTrack2D\n"
        "m = render.synthetic_motion('walk', 30, 30.0)\n"
        "kp = render.project(m, render.fit_camera(m.joints, 256, 256))\n"
        "model = make_raw_model()\n"
        "train = [n for n in sys.modules if n.startswith('mocanet_anim.train')]\n"
        "run_pipeline(PoseTrack2D(kp, np.ones((30, 15)), 30.0, (256, 256)), model, load_rig('mixamo'))\n"
        "print([n for n in sys.modules if n.startswith('mocanet_anim.train')] == train == [])\n"
    )
    from pathlib import Path

    tests = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tests)
    assert out.stdout.strip() == "True", out.stderr
