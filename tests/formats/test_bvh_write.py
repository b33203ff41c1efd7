"""BVH writer: grammar, channels, units, world-aligned rest frames, round trip, determinism."""

from __future__ import annotations

import re

import numpy as np
import pytest

from mocanet_anim import formats
from mocanet_anim.errors import FormatError
from mocanet_anim.formats import bvh
from mocanet_anim.formats._math import world_matrices


def test_hierarchy_channels_and_frame_time(tmp_path, anim):
    out = tmp_path / "clip.bvh"
    formats.write(anim, out, units="cm")
    text = out.read_text()
    assert text.startswith("HIERARCHY\nROOT rig:Hips\n") and text.endswith("\n")
    chans = re.findall(r"CHANNELS (\d) ([A-Za-z ]+)", text)
    assert chans[0] == ("6", "Xposition Yposition Zposition Zrotation Xrotation Yrotation")
    assert all(c == ("3", "Zrotation Xrotation Yrotation") for c in chans[1:])  # one order throughout
    assert len(chans) == anim.num_bones
    assert re.findall(r"(?:ROOT|JOINT) (\S+)", text) == list(anim.joint_names)
    assert f"Frames: {anim.num_frames}\nFrame Time: 0.03333333\n" in text
    motion = text.split("Frame Time: 0.03333333\n")[1].splitlines()
    assert len(motion) == anim.num_frames and all(len(ln.split()) == 3 + 3 * anim.num_bones for ln in motion)


def test_offsets_are_the_rig_in_the_chosen_units(anim):
    data_cm = bvh.animation_to_bvh(anim, units="cm")
    data_m = bvh.animation_to_bvh(anim, units="m")
    np.testing.assert_allclose(data_cm.offsets, 100 * data_m.offsets)
    # zero angles = the rest pose, with joint frames parallel to the world axes: summed OFFSETs are
    # the rest world positions
    rest = world_matrices(anim, rest=True)[:, :3, 3]
    pos = np.zeros_like(rest)
    for b, p in enumerate(anim.parents.tolist()):
        pos[b] = data_m.offsets[b] if p < 0 else pos[p] + data_m.offsets[b]
    np.testing.assert_allclose(pos, rest, atol=1e-12)
    np.testing.assert_allclose(data_cm.motion[:, :3], 100 * anim.root_translation)


@pytest.mark.parametrize("units", ["cm", "m"])
def test_world_positions_survive_the_file(tmp_path, anim, units):
    out = tmp_path / "clip.bvh"
    formats.write(anim, out, units=units)
    data = bvh.read_bvh(out)
    assert data.units == units and data.fps == 30.0
    got = data.world_positions() * data.scale_to_m
    want = world_matrices(anim)[..., :3, 3]
    np.testing.assert_allclose(got, want, atol=1e-6)


@pytest.mark.parametrize("units", ["cm", "m"])
def test_reader_gives_back_the_animation(tmp_path, anim, same_animation, units):
    out = tmp_path / "clip.bvh"
    formats.write(anim, out, units=units)
    back = formats.read(out)
    assert np.allclose(back.rest_rotations, [1, 0, 0, 0])  # BVH's rest: world-aligned frames
    same_animation(bvh.rebase_rest(back, anim), anim, rot_tol=1e-5, pos_tol=1e-5)


def test_units_default_to_the_rigs(tmp_path, anim):
    class CmRig:
        units = "cm"

    formats.write(anim, tmp_path / "cm.bvh", rig=CmRig())
    formats.write(anim, tmp_path / "m.bvh")
    assert bvh.read_bvh(tmp_path / "cm.bvh").units == "cm"
    assert bvh.read_bvh(tmp_path / "m.bvh").units == "m"
    with pytest.raises(FormatError, match="Y up"):
        formats.write(anim, tmp_path / "z.bvh", up_axis="Z")


def test_names_have_no_spaces(tmp_path, make_anim):
    a = make_anim(frames=3)
    a.joint_names = ("Hips root",) + a.joint_names[1:]
    out = tmp_path / "clip.bvh"
    formats.write(a, out)
    assert "ROOT Hips_root\n" in out.read_text()


def test_angles_are_unwrapped_over_time(tmp_path, make_anim):
    # a joint spinning steadily about Y: its Y angle must not jump by 360 degrees
    from scipy.spatial.transform import Rotation

    a = make_anim(frames=60, rest_spin=0.0)
    spin = Rotation.from_euler("Y", np.linspace(0, 3 * np.pi, 60)[:, None]).as_quat()[:, [3, 0, 1, 2]]
    a.rotations[:, 0] = spin
    data = bvh.animation_to_bvh(a, units="m")
    yaw = data.motion[:, 5]
    assert np.max(np.abs(np.diff(yaw))) < 10.0
    assert yaw[-1] - yaw[0] == pytest.approx(540.0, abs=1e-6)


def test_same_input_gives_identical_bytes(tmp_path, make_anim):
    formats.write(make_anim(seed=7), tmp_path / "one.bvh")
    formats.write(make_anim(seed=7), tmp_path / "two.bvh")
    assert (tmp_path / "one.bvh").read_bytes() == (tmp_path / "two.bvh").read_bytes()


def test_joints_not_in_depth_first_order(tmp_path, anim, same_animation):
    # breadth-first order (as SMPL's): the file lists joints depth first, its channels follow
    from mocanet_anim.types import Animation

    order = [0]
    for b in order:
        order.extend(int(c) for c in np.flatnonzero(anim.parents == b))
    new = {old: i for i, old in enumerate(order)}
    bfs = Animation(
        [anim.joint_names[b] for b in order],
        [-1] + [new[int(anim.parents[b])] for b in order[1:]],
        anim.rest_translations[order],
        anim.rest_rotations[order],
        anim.rotations[:, order],
        anim.root_translation,
        anim.fps,
    )
    assert [bfs.joint_names[i] for i in range(4)] != list(anim.joint_names[:4])
    out = tmp_path / "clip.bvh"
    formats.write(bfs, out)
    data = bvh.read_bvh(out)
    got = data.world_positions() * data.scale_to_m
    want = world_matrices(bfs)[..., :3, 3][:, [bfs.joint_names.index(n) for n in data.joint_names]]
    np.testing.assert_allclose(got, want, atol=1e-6)
    same_animation(bvh.rebase_rest(formats.read(out), bfs), bfs)
