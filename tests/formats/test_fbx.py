"""FBX: our writer read back by three independent readers, our ufbx reader, bad input, determinism.

A real CMU walk (1 s at 30 fps) is solved onto every built-in rig and written as FBX under every
engine preset (units, up axis and root bone as :mod:`mocanet_anim.formats.presets` says). Each
file is then read by

* **ufbx** (PyPI ``ufbx``, through :func:`mocanet_anim.formats.read`), converting to Y up, metres;
* **Assimp** (Debian ``assimp-utils``: ``assimp dump FILE OUT.assxml -l``, no post-processing;
  the XML dump's node matrices and animation keys are composed here, then the file's declared
  units and up axis undone);
* **Blender** (``bpy.ops.import_scene.fbx``, default options: its own axis and unit conversion),

and every joint's world position on every frame must match the animation's own forward
kinematics within 0.5 % of the rig's height, with no warnings from any reader (ufbx's warning
list, Assimp's log, Blender's console). Readers that are missing skip, or fail under
``MOCANET_REQUIRE_SHARED=1``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from mocanet_anim import formats
from mocanet_anim.errors import FormatError, MocanetError
from mocanet_anim.formats import _fbx_binary as fb
from mocanet_anim.formats._math import character_height, quat_to_matrix, world_matrices
from mocanet_anim.formats.fbx import _global_settings, _header, write_fbx
from mocanet_anim.formats.presets import PRESET_NAMES, apply_preset

CLIP = "cmu/przestr_motion-capture/03/03_01.bvh"
RIGS = ("canonical", "mixamo", "smpl", "ue5_mannequin")
TOL = 0.005  # of the rig's height
_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def missing(reason: str) -> None:
    """Skip, or fail under MOCANET_REQUIRE_SHARED=1 (as ``tests/conftest.py``'s ``missing`` does)."""
    if os.environ.get("MOCANET_REQUIRE_SHARED") == "1":
        pytest.fail(f"{reason} (MOCANET_REQUIRE_SHARED=1 turns this skip into a failure)", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="module")
def written(shared_data: Path, tmp_path_factory):
    """{(rig, preset): (animation written, options, path)} for every built-in rig and preset."""
    from mocanet_anim.mocap import load_mocap
    from mocanet_anim.rigs import load_rig, solve_ik

    folder = tmp_path_factory.mktemp("fbx")
    joints = load_mocap(shared_data / "mocap" / CLIP, fps=30.0, start=0.0, end=1.0)
    out = {}
    for rig_name in RIGS:
        rig = load_rig(rig_name)
        anim = solve_ik(joints, rig)
        for preset in PRESET_NAMES:
            prepared, opts = apply_preset(anim, preset, ".fbx")
            path = folder / f"{rig_name}_{preset}.fbx"
            formats.write(prepared, path, rig=rig, **opts)
            out[rig_name, preset] = (prepared, opts, path)
    return out


CASES = [(r, p) for r in RIGS for p in PRESET_NAMES]


def _fk(anim) -> np.ndarray:
    return world_matrices(anim)[..., :3, 3]  # (T, B, 3), metres, Y up


def _check(anim, got: np.ndarray, what: str) -> float:
    want = _fk(anim)
    assert got.shape == want.shape, (what, got.shape, want.shape)
    err = float(np.abs(got - want).max())
    height = character_height(anim)
    assert err <= TOL * height, f"{what}: max joint error {err:.4g} m > {TOL:.1%} of {height:.3f} m"
    return err


def test_presets_set_units_and_axes(written):
    import ufbx

    from mocanet_anim.formats import fbx_read

    for (rig_name, preset), (_, opts, path) in written.items():
        scene = ufbx.load_file(str(path))  # no conversion: what the file declares
        fbx_read._k(scene)  # keep the wrapper alive (see fbx_read's docstring)
        settings = fbx_read._k(scene.settings)
        want_m = 0.01 if opts["units"] == "cm" else 1.0
        assert settings.unit_meters == pytest.approx(want_m), (rig_name, preset)
        up = settings.axes.up
        assert up == (ufbx.CoordinateAxis.POSITIVE_Z if opts["up_axis"] == "Z" else ufbx.CoordinateAxis.POSITIVE_Y)
        assert settings.frames_per_second == pytest.approx(30.0)
    assert {written[r, "unreal"][1]["units"] for r in RIGS} == {"cm"}
    assert {written[r, "unity"][1]["up_axis"] for r in RIGS} == {"Y"}


@pytest.mark.parametrize(("rig_name", "preset"), CASES)
def test_ufbx_reads_the_same_motion(written, rig_name, preset):
    anim, _, path = written[rig_name, preset]
    back = formats.read(path)
    assert back.meta["warnings"] == []
    assert back.joint_names == anim.joint_names
    assert back.num_frames == anim.num_frames and back.fps == pytest.approx(anim.fps)
    _check(anim, _fk(back), f"ufbx {path.name}")
    # the rest pose (bind pose) and the local rotations come back too
    np.testing.assert_allclose(
        world_matrices(back, rest=True)[:, :3, 3], world_matrices(anim, rest=True)[:, :3, 3], atol=1e-5
    )
    sign = np.sign(np.sum(back.rotations * anim.rotations, axis=-1, keepdims=True))
    np.testing.assert_allclose(back.rotations * sign, anim.rotations, atol=2e-4)


# --------------------------------------------------------------------------------------------
# Assimp


@pytest.fixture(scope="module")
def assimp_exe() -> str:
    exe = shutil.which("assimp")
    if exe is None:
        missing("the assimp command is not on PATH (apt-get install assimp-utils)")
    return exe


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()], dtype=np.float64)


def assimp_positions(exe: str, path: Path, tmp: Path, names: tuple[str, ...], frames: int) -> tuple[np.ndarray, str]:
    """World positions ``(T, B, 3)`` in the file's units and axes from Assimp's XML dump, and its log."""
    out = tmp / (path.stem + ".assxml")
    proc = subprocess.run([exe, "dump", str(path), str(out), "-l"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    root = ET.parse(out).getroot()
    scene = root.find("Scene")
    local: dict[str, np.ndarray] = {}
    parent: dict[str, str | None] = {}
    order: list[str] = []

    def walk(node, up):
        name = node.get("name")
        local[name] = _floats(node.find("Matrix4").text).reshape(4, 4)
        parent[name] = up
        order.append(name)
        kids = node.find("NodeList")
        for child in kids.findall("Node") if kids is not None else []:
            walk(child, name)

    walk(scene.find("Node"), None)
    tracks: dict[str, np.ndarray] = {}
    anims = scene.find("AnimationList")
    assert anims is not None and len(anims.findall("Animation")) == 1
    for na in anims.find("Animation").find("NodeAnimList").findall("NodeAnim"):
        pos = np.array([_floats(k.text) for k in na.find("PositionKeyList").findall("PositionKey")])
        rot = np.array([_floats(k.text) for k in na.find("RotationKeyList").findall("RotationKey")])  # x y z w
        scl = np.array([_floats(k.text) for k in na.find("ScalingKeyList").findall("ScalingKey")])
        take = lambda a: a[np.minimum(np.arange(frames), len(a) - 1)]  # noqa: E731 - one key = constant
        m = np.zeros((frames, 4, 4))
        m[:, :3, :3] = quat_to_matrix(take(rot)[:, [3, 0, 1, 2]]) * take(scl)[:, None, :]
        m[:, :3, 3] = take(pos)
        m[:, 3, 3] = 1.0
        tracks[na.get("node")] = m
    world: dict[str, np.ndarray] = {}
    for name in order:
        m = tracks.get(name, np.broadcast_to(local[name], (frames, 4, 4)))
        world[name] = m if parent[name] is None else world[parent[name]] @ m
    return np.stack([world[n][:, :3, 3] for n in names], axis=1), proc.stdout + proc.stderr


@pytest.mark.parametrize(("rig_name", "preset"), CASES)
def test_assimp_reads_the_same_motion(written, assimp_exe, tmp_path, rig_name, preset):
    anim, opts, path = written[rig_name, preset]
    pos, log = assimp_positions(assimp_exe, path, tmp_path, anim.joint_names, anim.num_frames)
    bad = [line for line in log.splitlines() if line.startswith(("Warn", "Error"))]
    assert bad == [], bad
    # undo what the file declares (Assimp keeps the file's units and axes)
    pos = pos * (0.01 if opts["units"] == "cm" else 1.0)
    if opts["up_axis"] == "Z":
        pos = pos @ _Y_TO_Z  # = (Y_TO_Z^T p) per row
    _check(anim, pos, f"assimp {path.name}")


# --------------------------------------------------------------------------------------------
# Blender


def _sample_armature(bpy, arm) -> tuple[list[str], np.ndarray, int]:
    """Bone names and world head positions per frame ``(T, B, 3)`` of an imported armature."""
    start, end = (int(round(x)) for x in arm.animation_data.action.frame_range)
    names = [pb.name for pb in arm.pose.bones]
    mw = np.array(arm.matrix_world)
    out = []
    for f in range(start, end + 1):
        bpy.context.scene.frame_set(f)
        heads = np.array([list(pb.head) for pb in arm.pose.bones])
        out.append(heads @ mw[:3, :3].T + mw[:3, 3])
    return names, np.array(out), end - start + 1


@pytest.mark.slow
def test_blender_reads_the_same_motion(written, bpy_module, blender_check, capfd):
    bpy = bpy_module
    done = 0
    for anim, _, path in written.values():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        capfd.readouterr()
        result = bpy.ops.import_scene.fbx(filepath=str(path))
        log = capfd.readouterr()
        assert result == {"FINISHED"}
        noisy = [ln for ln in (log.out + log.err).splitlines() if "warn" in ln.lower() or "error" in ln.lower()]
        assert noisy == [], (path.name, noisy)
        arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
        assert len(arms) == 1
        assert bpy.context.scene.render.fps == 30
        names, got, frames = _sample_armature(bpy, arms[0])
        assert frames == anim.num_frames
        idx = blender_check.our_index(anim, names)
        assert sorted(idx) == list(range(anim.num_bones))
        want = blender_check.to_blender(_fk(anim)[:, idx])
        err = float(np.abs(got - want).max())
        assert err <= TOL * character_height(anim), f"Blender {path.name}: {err:.4g} m"
        assert [o.type for o in bpy.data.objects].count("MESH") == 1  # the skinned body
        done += 1
    assert done == len(CASES)


# --------------------------------------------------------------------------------------------
# determinism, options, characters, bad input


def test_writing_twice_gives_identical_bytes(written, tmp_path):
    for anim, opts, path in list(written.values())[::3]:
        again = tmp_path / f"again_{path.name}"
        formats.write(anim, again, **opts)
        assert again.read_bytes() == path.read_bytes(), path.name


def test_header_and_footer(anim):
    data = write_fbx(anim)
    assert data.startswith(b"Kaydara FBX Binary  \x00\x1a\x00") and data[23:27] == (7400).to_bytes(4, "little")
    assert data.endswith(fb.FOOT_MAGIC) and data[-140:-136] == (7400).to_bytes(4, "little")
    assert write_fbx(anim, mesh=False) != data and len(write_fbx(anim, mesh=False)) < len(data)


def test_euler_conversion_round_trips():
    from scipy.spatial.transform import Rotation

    from mocanet_anim.formats.fbx import to_euler_xyz

    r = Rotation.random(500, random_state=1)
    eul = to_euler_xyz(r.as_matrix())
    back = Rotation.from_euler("xyz", eul, degrees=True)  # extrinsic x, y, z: R = Rz Ry Rx
    assert np.abs((back.inv() * r).magnitude()).max() < 1e-9
    gimbal = Rotation.from_euler("xyz", [[10.0, 90.0, 30.0], [-5.0, -90.0, 0.0]], degrees=True)
    back = Rotation.from_euler("xyz", to_euler_xyz(gimbal.as_matrix()), degrees=True)
    assert np.abs((back.inv() * gimbal).magnitude()).max() < 1e-6


def test_euler_keys_interpolate_through_full_turns(tmp_path):
    """A root turning round twice while tumbling (y through ±90°): ufbx, interpolating the written
    Euler keys half-way between frames, stays within 1° of the quaternion slerp (keys never spin)."""
    from scipy.spatial.transform import Rotation, Slerp

    from mocanet_anim.types import Animation

    n = 200
    t = np.linspace(0.0, 1.0, n)
    r = Rotation.from_euler("YX", np.stack([720.0 * t, 30.0 * np.sin(6 * t)], -1), degrees=True)
    r = r * Rotation.from_rotvec(np.outer(np.sin(9 * t), [0.3, 0.1, -0.2]))
    q = r.as_quat()[:, [3, 0, 1, 2]]
    anim = Animation(
        ("root", "tip"),
        np.array([-1, 0]),
        np.array([[0, 1.0, 0], [0, 0.5, 0]]),
        np.tile([1.0, 0, 0, 0], (2, 1)),
        np.stack([q, np.tile([1.0, 0, 0, 0], (n, 1))], 1),
        np.tile([0, 1.0, 0], (n, 1)),
        30.0,
    )
    path = tmp_path / "spin.fbx"
    formats.write(anim, path, mesh=False)
    import ufbx

    from mocanet_anim.formats import fbx_read

    scene = fbx_read._k(ufbx.load_file(str(path)))
    root = next(nd for nd in fbx_read._tree(scene)[0] if nd.name == "root")
    anim_obj = fbx_read._k(scene.anim)
    mids = (np.arange(n - 1) + 0.5) / 30.0
    got = Rotation.from_quat([tuple(root.evaluate_transform(anim_obj, float(m)).rotation) for m in mids])
    want = Slerp(np.arange(n) / 30.0, r)(mids)
    assert np.degrees((got.inv() * want).magnitude()).max() < 1.0


def test_bad_options(anim, tmp_path):
    with pytest.raises(FormatError, match="unknown units"):
        formats.write(anim, tmp_path / "x.fbx", units="mm")
    with pytest.raises(FormatError, match="unknown up axis"):
        formats.write(anim, tmp_path / "x.fbx", up_axis="X")
    assert list(tmp_path.iterdir()) == []


def test_fbx_character_as_rig(written):
    from mocanet_anim.formats.character import read_character

    _, _, path = written["mixamo", "blender"]
    rig, mapping, sk = read_character(path)
    assert sk.format == "FBX" and sk.units == "m"
    assert sk.names[0] == "mixamorig:Hips" and sk.scale_above == pytest.approx(1.0)
    assert not mapping.missing()
    _, _, path = written["ue5_mannequin", "unreal"]
    rig, mapping, sk = read_character(path)
    assert sk.units == "cm" and not mapping.missing()


@pytest.mark.parametrize(
    ("rig_name", "preset"), [("mixamo", "blender"), ("ue5_mannequin", "unreal"), ("smpl", "unity")]
)
def test_convert_from_an_fbx_animation(written, shared_data, tmp_path, cli_runner, rig_name, preset):
    """``convert SRC.fbx``: the FBX's skeleton is mapped like a character's; the joints follow the walk."""
    from _characters import bone_direction_errors

    from _helpers import invoke
    from mocanet_anim.mocap import load_mocap
    from mocanet_anim.types import Joints3D

    _, _, path = written[rig_name, preset]
    out = tmp_path / "joints.npz"
    invoke(cli_runner, ["convert", path, "--rig", "canonical", "-o", out])
    got = Joints3D.load(out)
    truth = load_mocap(shared_data / "mocap" / CLIP, fps=30.0, start=0.0, end=1.0)
    assert got.num_frames == truth.num_frames and got.fps == pytest.approx(30.0)
    err = bone_direction_errors(got.joints, truth.joints)[:, 1:]  # limb directions, degrees (no nose)
    assert np.median(err) < 5.0, np.median(err, axis=0)
    # and onto another rig, as an animation
    invoke(cli_runner, ["convert", path, "--rig", "smpl", "-o", tmp_path / "smpl.glb"])
    assert formats.read(tmp_path / "smpl.glb").num_frames == truth.num_frames


def _ascii_fbx() -> bytes:
    return b"""; FBX 7.4.0 project file
FBXHeaderExtension:  {
\tFBXHeaderVersion: 1003
\tFBXVersion: 7400
}
Objects:  {
\tNodeAttribute: 1, "NodeAttribute::Hips", "LimbNode" {
\t\tTypeFlags: "Skeleton"
\t}
\tNodeAttribute: 2, "NodeAttribute::Spine", "LimbNode" {
\t\tTypeFlags: "Skeleton"
\t}
\tModel: 10, "Model::Hips", "LimbNode" {
\t\tVersion: 232
\t\tProperties70:  {
\t\t\tP: "Lcl Translation", "Lcl Translation", "", "A",0,100,0
\t\t}
\t}
\tModel: 11, "Model::Spine", "LimbNode" {
\t\tVersion: 232
\t\tProperties70:  {
\t\t\tP: "Lcl Translation", "Lcl Translation", "", "A",0,20,0
\t\t}
\t}
}
Connections:  {
\tC: "OO",1,10
\tC: "OO",2,11
\tC: "OO",10,0
\tC: "OO",11,10
}
"""


def test_ascii_fbx_is_read(tmp_path):
    path = tmp_path / "ascii.fbx"
    path.write_bytes(_ascii_fbx())
    anim = formats.read(path)  # ufbx reads ASCII FBX as well
    assert anim.joint_names == ("Hips", "Spine") and anim.num_frames == 1
    np.testing.assert_allclose(anim.rest_translations[1], [0.0, 0.2, 0.0], atol=1e-9)  # cm by default


def _no_skeleton() -> bytes:
    objects = fb.Node("Objects")
    objects.add("Model", fb.I64(5), fb.name_class("Cube", "Model"), "Null").add("Version", 232)
    conns = fb.Node("Connections")
    conns.add("C", "OO", fb.I64(5), fb.I64(0))
    return fb.encode_document(_header() + [_global_settings("m", "Y", 30.0, 0), objects, conns])


@pytest.mark.parametrize("case", ["truncated", "truncated_end", "header_only", "not_fbx", "empty", "no_skeleton"])
def test_bad_input_is_one_line_and_writes_nothing(anim, tmp_path, cli_runner, case):
    good = write_fbx(anim)
    data = {
        "truncated": good[: len(good) // 2],
        "truncated_end": good[:-300],
        "header_only": good[:27],
        "not_fbx": b"PK\x03\x04 this is a zip, not an FBX" * 10,
        "empty": b"",
        "no_skeleton": _no_skeleton(),
    }[case]
    src = tmp_path / "in.fbx"
    src.write_bytes(data)
    with pytest.raises(MocanetError) as err:
        formats.read(src)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(str(src)), msg
    from _helpers import assert_clean_error, invoke, no_new_files

    before = {p.name for p in tmp_path.iterdir()}
    assert_clean_error(invoke(cli_runner, ["inspect", src], exit_code=1), "in.fbx")
    with pytest.raises(MocanetError):  # and as a character file (--rig)
        from mocanet_anim.formats.character import read_character

        read_character(src)
    no_new_files(tmp_path, before)
