"""The shared mocap: the shipped split file and real clips through the training data pipeline."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mocanet_anim import skeleton
from mocanet_anim.train import data as tdata
from mocanet_anim.train.config import TrainConfig

pytestmark = pytest.mark.shared


def test_the_shipped_split_holds_out_whole_subjects_and_takes(shared_data):
    split = tdata.read_split(tdata.BUILTIN_SPLIT)
    root = shared_data / "mocap"
    seen: dict[str, str] = {}
    for name, files in split["files"].items():
        for rel in files:
            assert (root / rel).is_file(), rel
            group = tdata.split_group(rel)
            assert seen.setdefault(group, name) == name, f"group {group} is in two splits"
            assert split["groups"][group] == name
    for name in ("test", "val"):
        assert any(f.startswith("cmu/") for f in split["files"][name])
        assert any(f.startswith("bandai_namco/") for f in split["files"][name])
    n = {k: len(v) for k, v in split["files"].items()}
    assert n["train"] > 4 * (n["val"] + n["test"]) / 2


def test_real_cmu_clips_make_batches(shared_data):
    folder = shared_data / "mocap" / "cmu"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clips = tdata.load_mocap_clips([str(folder)], fps=30.0, min_frames=64)
    groups = {c.group for c in clips}
    assert {"cmu-07", "cmu-13", "cmu-60", "cmu-martial"} <= groups
    h = np.median([skeleton.height(c.joints) for c in clips])
    assert 1.1 < h < 1.6  # metres: neck + spine + thigh + shin of an adult
    b = tdata.BatchSource(clips, TrainConfig(), seed=0).batch(0, 8)
    assert b["x2d"].shape == (8, 64, 15, 2) and np.isfinite(b["x2d_s"]).all()
