"""Fixtures of the training tests: small synthetic BVH clips written at test time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

# Mixamo-named skeleton (cm, Y up, facing +Z, X to the character's left): name, parent, offset
BONES: tuple[tuple[str, int, tuple[float, float, float]], ...] = (
    ("Hips", -1, (0.0, 95.0, 0.0)),
    ("Spine", 0, (0.0, 10.0, 0.0)),
    ("Spine1", 1, (0.0, 12.0, 0.0)),
    ("Spine2", 2, (0.0, 12.0, 0.0)),
    ("Neck", 3, (0.0, 14.0, 0.0)),
    ("Head", 4, (0.0, 9.0, 2.0)),
    ("LeftShoulder", 3, (6.0, 11.0, 0.0)),
    ("LeftArm", 6, (12.0, 0.0, 0.0)),
    ("LeftForeArm", 7, (27.0, 0.0, 0.0)),
    ("LeftHand", 8, (25.0, 0.0, 0.0)),
    ("RightShoulder", 3, (-6.0, 11.0, 0.0)),
    ("RightArm", 10, (-12.0, 0.0, 0.0)),
    ("RightForeArm", 11, (-27.0, 0.0, 0.0)),
    ("RightHand", 12, (-25.0, 0.0, 0.0)),
    ("LeftUpLeg", 0, (9.0, -6.0, 0.0)),
    ("LeftLeg", 14, (0.0, -42.0, 0.0)),
    ("LeftFoot", 15, (0.0, -41.0, 0.0)),
    ("RightUpLeg", 0, (-9.0, -6.0, 0.0)),
    ("RightLeg", 17, (0.0, -42.0, 0.0)),
    ("RightFoot", 18, (0.0, -41.0, 0.0)),
)


def write_bvh(path: Path, n_frames: int, seed: int, names: tuple[str, ...] | None = None, limb: float = 1.0) -> Path:
    """A walking-like BVH clip at 30 fps: smooth random joint angles, root moving forward."""
    rng = np.random.default_rng(seed)
    names = names or tuple(b[0] for b in BONES)
    children: dict[int, list[int]] = {}
    for i, (_, parent, _) in enumerate(BONES):
        children.setdefault(parent, []).append(i)
    lines = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        pad = "  " * depth
        off = np.array(BONES[i][2]) * (limb if i else 1.0)
        kind = "ROOT" if BONES[i][1] < 0 else "JOINT"
        lines.append(f"{pad}{kind} {names[i]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {off[0]:.4f} {off[1]:.4f} {off[2]:.4f}")
        if BONES[i][1] < 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        for c in children.get(i, []):
            emit(c, depth + 1)
        if i not in children:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET 0.0 -5.0 0.0")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    t = np.arange(n_frames) / 30.0
    n = len(BONES)
    freq = rng.uniform(0.5, 1.5, size=(n, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(n, 3))
    amp = rng.uniform(5, 30, size=(n, 3))  # degrees
    angles = amp[None] * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])  # (T, n, 3) z, x, y
    angles[:, 7, 0] -= 70.0  # left arm down
    angles[:, 11, 0] += 70.0  # right arm down
    speed = rng.uniform(20, 120)  # cm/s
    yaw_rate = rng.uniform(-20, 20)  # deg/s
    root = np.stack((np.zeros_like(t), 95.0 + 2 * np.sin(4 * np.pi * t), speed * t), axis=1)
    angles[:, 0, 2] = yaw_rate * t
    lines += ["MOTION", f"Frames: {n_frames}", "Frame Time: 0.0333333"]
    for k in range(n_frames):
        vals = list(root[k]) + list(angles[k].reshape(-1))
        lines.append(" ".join(f"{v:.4f}" for v in vals))
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="session")
def synth_mocap(tmp_path_factory) -> Path:
    """``root/synth/<subject>/<clip>.bvh``: 4 subjects x 2 clips of 110 frames, varied proportions."""
    root = tmp_path_factory.mktemp("mocap")
    for s in range(4):
        folder = root / "synth" / f"subject{s}"
        folder.mkdir(parents=True)
        for c in range(2):
            write_bvh(folder / f"clip{c}.bvh", 110, seed=10 * s + c, limb=0.85 + 0.1 * s)
    return root


@pytest.fixture
def tiny_config(tmp_path, synth_mocap) -> Path:
    """A tiny, fast training config on :func:`synth_mocap`."""
    path = tmp_path / "tiny.toml"
    path.write_text(
        f'data = ["{synth_mocap.as_posix()}"]\n'
        "val_fraction = 0.25\ntest_fraction = 0.25\n"
        "batch_size = 4\nmax_steps = 12\nlog_every = 2\nval_every = 6\nckpt_every = 4\n"
        "val_pairs = 8\nval_batches = 1\nstats_windows = 64\nnum_threads = 1\nprogress = false\n"
    )
    return path


@pytest.fixture
def bvh_writer():
    """:func:`write_bvh`, for tests that build their own folders."""
    return write_bvh


@pytest.fixture
def odd_names() -> tuple[str, ...]:
    """Bone names no mocap profile knows (the skeleton is mapped by its shape)."""
    return tuple(f"Bone{i}" for i in range(len(BONES)))


def write_unmappable_bvh(path: Path, n_frames: int = 110) -> Path:
    """A readable BVH file of two bones in a chain: no body to map onto the canonical joints."""
    lines = [
        "HIERARCHY",
        "ROOT Base",
        "{",
        "  OFFSET 0 0 0",
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        "  JOINT Arm",
        "  {",
        "    OFFSET 0 50 0",
        "    CHANNELS 3 Zrotation Xrotation Yrotation",
        "    End Site",
        "    {",
        "      OFFSET 0 50 0",
        "    }",
        "  }",
        "}",
        "MOTION",
        f"Frames: {n_frames}",
        "Frame Time: 0.0333333",
    ]
    lines += [" ".join(["0"] * 9)] * n_frames
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def unmappable_bvh():
    """:func:`write_unmappable_bvh`, for tests that build their own folders."""
    return write_unmappable_bvh
