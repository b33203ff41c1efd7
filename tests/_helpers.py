"""Helpers shared by the tests (importable as ``_helpers``: ``tests/`` is on pytest's pythonpath)."""

from __future__ import annotations

from pathlib import Path

from click.testing import Result

from mocanet_anim.cli import cli

SHARED_HINT = "../shared/data"


def invoke(runner, args: list[str], exit_code: int = 0) -> Result:
    """Run the CLI in-process and check its exit code; the message says what went wrong."""
    result = runner.invoke(cli, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == exit_code, (
        f"exit {result.exit_code} != {exit_code}\nstdout: {result.stdout}\nstderr: {result.stderr}"
    )
    return result


def assert_clean_error(result: Result, *fragments: str) -> None:
    """A user error: non-zero exit, one line on stderr naming the problem, no traceback."""
    assert result.exit_code != 0
    err = result.stderr.strip()
    assert "Traceback" not in err and "Traceback" not in result.stdout
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected a one-line message, got: {err!r}"
    for frag in fragments:
        assert frag.lower() in lines[0].lower(), f"{frag!r} not in {lines[0]!r}"


def no_new_files(folder: Path, before: set[str]) -> None:
    """Nothing was left behind in ``folder`` (no partial or temporary file)."""
    after = {p.name for p in Path(folder).iterdir()}
    assert after == before, f"files left behind: {sorted(after - before)}"


def make_test_model(seed: int = 0, fps: float = 30.0):
    """A randomly initialised MoCaNet with real learning-space statistics and a tame output.

    The statistics come from synthetic walks, squats and waves; the view encoder's last layer gives
    the identity view and the decoder's last layer is scaled down, so the decoded body stays near
    the mean pose plus a small, smooth, random motion (a stand-in for a trained model that keeps
    the tests independent of any training run).
    """
    import numpy as np
    import torch

    from mocanet_anim import render
    from mocanet_anim.model import MoCaNet, space

    torch.manual_seed(seed)
    model = MoCaNet()
    seqs = [render.synthetic_motion(k, 64, fps, turn=t).joints for k in ("walk", "squat", "wave") for t in (0.0, 90.0)]
    model.set_stats(*space.compute_stats(torch.from_numpy(np.stack(seqs))))
    with torch.no_grad():
        view_last = [m for m in model.view_encoder.modules() if isinstance(m, torch.nn.Conv1d)][-1]
        view_last.weight.mul_(0.0)
        view_last.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]))
        dec_last = [m for m in model.decoder.modules() if isinstance(m, torch.nn.Conv1d)][-1]
        dec_last.weight.mul_(0.02)
    return model.eval()


def make_raw_model(seed: int = 1):
    """A randomly initialised MoCaNet, statistics from one synthetic walk, no taming: its output
    changes with every input frame (for the windowed-inference tests)."""
    import torch

    from mocanet_anim import render
    from mocanet_anim.model import MoCaNet, space

    torch.manual_seed(seed)
    model = MoCaNet()
    walk = render.synthetic_motion("walk", 64).joints
    model.set_stats(*space.compute_stats(torch.from_numpy(walk[None])))
    return model.eval()


def mocap_clip(seed: int, frames: int = 80, yaw: float = 0.0, knee_forward: float = 0.05):
    """A training clip of a standing body (facing +Z, X to its left) that wobbles, 15 canonical joints in metres.

    ``knee_forward`` puts the knees that far in front of the hip-ankle line (0: straight legs);
    ``yaw`` turns the whole clip about the vertical (radians).
    """
    import numpy as np  # noqa: PLC0415

    from mocanet_anim import skeleton  # noqa: PLC0415
    from mocanet_anim.train import data as tdata  # noqa: PLC0415

    rng = np.random.default_rng(seed)
    base = np.array(
        [
            [0, 1.6, 0.1],
            [0, 1.45, 0],
            [-0.2, 1.45, 0],
            [-0.25, 1.2, 0],
            [-0.3, 0.95, 0],
            [0.2, 1.45, 0],
            [0.25, 1.2, 0],
            [0.3, 0.95, 0],
            [0, 0.95, 0],
            [-0.1, 0.95, 0],
            [-0.1, 0.5, knee_forward],
            [-0.1, 0.08, 0],
            [0.1, 0.95, 0],
            [0.1, 0.5, knee_forward],
            [0.1, 0.08, 0],
        ]
    )
    wobble = 0.05 * np.sin(np.arange(frames)[:, None, None] / 5.0 + rng.uniform(0, 6, (1, 15, 3)))
    joints = skeleton.recompute_neck_and_hip(base[None] + wobble)
    c, s = np.cos(yaw), np.sin(yaw)
    joints = joints @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T
    return tdata.Clip(f"c{seed}.bvh", joints.astype(np.float32), f"g{seed}")


def stick_rest_pose():
    """A (15, 3) upright body facing +Z, built from the limb table."""
    import numpy as np  # noqa: PLC0415

    from mocanet_anim import skeleton  # noqa: PLC0415

    offsets = {
        0: (0, 0.15, 0.05),
        1: (0, 0.5, 0),
        2: (-0.18, 0, 0),
        3: (-0.25, 0, 0),
        4: (-0.22, 0, 0),
        5: (0.18, 0, 0),
        6: (0.25, 0, 0),
        7: (0.22, 0, 0),
        9: (-0.1, 0, 0),
        10: (0, -0.42, 0),
        11: (0, -0.4, 0),
        12: (0.1, 0, 0),
        13: (0, -0.42, 0),
        14: (0, -0.4, 0),
    }
    j = np.zeros((15, 3))
    j[8] = (0, 1.0, 0)
    for k in skeleton.TOPO_ORDER[1:]:
        j[k] = j[skeleton.PARENTS[k]] + offsets[k]
    return j


#: the acceptance of a character standing on the floor (metres): the lowest foot joint during contacts
FLOOR_MEDIAN_TOL = 0.02
FLOOR_SINK_TOL = 0.03


def planted_foot_clearance(anim, rig, per_foot: bool = False):
    """How high the lowest foot joint of each planted foot is above where it stands at rest, metres.

    Computed from ``anim`` as a file gives it back (forward kinematics of its own rest pose and
    keys): the foot joints are the ankle bone and the bones below it (ball, toe, toe end); each
    one's height above the floor ``y = 0`` less its height above the floor in the rig's rest pose
    (so a rig standing at rest gives 0: its ankle at its rest ankle height, its toes at theirs).
    The frames are those where :func:`mocanet_anim.motion.feet.detect_contacts` finds the foot
    planted on the animation's canonical joints.

    Returns:
        ``(N,)`` one value per planted foot and frame; with ``per_foot``, a list of one such
        array per foot.
    """
    import numpy as np  # noqa: PLC0415

    from mocanet_anim.motion.feet import detect_contacts  # noqa: PLC0415
    from mocanet_anim.rigs import forward_kinematics  # noqa: PLC0415

    assert tuple(anim.joint_names) == tuple(rig.bone_names)
    pos, world = forward_kinematics(anim)
    contacts = detect_contacts(rig.joints_from_pose(pos, world), anim.fps)
    assert contacts.any(axis=0).all(), "each foot is planted at some time"
    rest = rig.rest_heights()
    out = [
        (pos[contacts[:, k]][:, list(chain), 1] - rest[list(chain)]).min(axis=1) for k, chain in enumerate(rig.feet())
    ]
    return out if per_foot else np.concatenate(out)


def assert_each_foot_on_the_floor(anim, rig, what: str) -> None:
    """:func:`assert_on_the_floor` for each foot on its own (one foot floating while the other
    stands does not pass as a median of both)."""
    for k, clearance in enumerate(planted_foot_clearance(anim, rig, per_foot=True)):
        assert_on_the_floor(clearance, f"{what}, foot {rig.bone_names[rig.feet()[k][0]]}")


def assert_on_the_floor(clearance, what: str) -> None:
    """The planted feet of :func:`planted_foot_clearance` stand on the floor: median within 2 cm, none 3 cm under."""
    import numpy as np  # noqa: PLC0415

    med, low = float(np.median(clearance)), float(np.min(clearance))
    assert abs(med) <= FLOOR_MEDIAN_TOL, f"{what}: planted feet {100 * med:+.1f} cm off the floor (median)"
    assert low >= -FLOOR_SINK_TOL, f"{what}: a planted foot {100 * -low:.1f} cm below the floor"


def held_out_walk(shared_data, seconds: float = 3.0):
    """The first walk of the built-in split's test group (motion no network trained on): its first
    ``seconds`` as :func:`mocanet_anim.mocap.load_mocap` gives them at 30 fps."""
    from mocanet_anim.mocap import iter_mocap_files, load_mocap  # noqa: PLC0415
    from mocanet_anim.train.data import BUILTIN_SPLIT, read_split, split_group  # noqa: PLC0415

    root = shared_data / "mocap"
    groups = read_split(BUILTIN_SPLIT)["groups"]
    bvh = next(
        p
        for p in iter_mocap_files(root)
        if groups.get(split_group(str(p.relative_to(root)))) == "test" and "walk" in p.name
    )
    return load_mocap(bvh, fps=30.0, end=seconds)
