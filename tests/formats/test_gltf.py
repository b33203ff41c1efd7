"""glTF/GLB writer and reader: Khronos validator, structure, round trip, determinism."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from mocanet_anim import formats
from mocanet_anim.errors import FormatError
from mocanet_anim.formats import _gltf_doc, checks, gltf
from mocanet_anim.formats._math import world_matrices
from mocanet_anim.formats._mesh import body_mesh


def _glb_json(data: bytes) -> dict:
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, total) == (b"glTF", 2, len(data))
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    assert jtype == b"JSON" and jlen % 4 == 0
    return json.loads(data[20 : 20 + jlen])


@pytest.mark.parametrize("ext", [".glb", ".gltf"])
@pytest.mark.parametrize("mesh", [True, False])
def test_validator_reports_no_errors_or_warnings(tmp_path, node_exe, anim, ext, mesh):
    out = tmp_path / f"clip{ext}"
    formats.write(anim, out, mesh=mesh)
    report = checks.validate_gltf(out, node=node_exe)
    issues = report["issues"]
    assert issues["numErrors"] == 0, checks.gltf_messages(report, 0)
    assert issues["numWarnings"] == 0, checks.gltf_messages(report, 1)
    infos = checks.gltf_messages(report, 2)
    if mesh:
        assert infos == []  # every object is used
    else:
        # Justified: without a mesh nothing references the skin, yet it is kept so that importers
        # (Blender's among them) build an armature from its joints instead of loose empties.
        assert infos == [("UNUSED_OBJECT", "This object may be unused.", "/skins/0")]
    assert report["info"]["animationCount"] == 1
    assert report["info"]["hasSkins"] is True


def test_structure_follows_the_spec_and_the_rig(anim):
    doc = _glb_json(gltf.write_glb(anim))
    nodes = doc["nodes"]
    assert [n["name"] for n in nodes[: anim.num_bones]] == list(anim.joint_names)  # names kept, ':' included
    assert all("matrix" not in n for n in nodes)
    for b in range(anim.num_bones):
        np.testing.assert_allclose(nodes[b]["translation"], anim.rest_translations[b], atol=1e-12)
        w, x, y, z = anim.rest_rotations[b]
        np.testing.assert_allclose(nodes[b]["rotation"], [x, y, z, w], atol=1e-12)  # xyzw
    skin = doc["skins"][0]
    assert skin["joints"] == list(range(anim.num_bones)) and skin["skeleton"] == 0
    body = nodes[anim.num_bones]
    assert body["mesh"] == 0 and body["skin"] == 0
    assert doc["scenes"][0]["nodes"] == [0, anim.num_bones]  # the skinned mesh sits at the scene root
    ch = doc["animations"][0]["channels"]
    assert {(c["target"]["node"], c["target"]["path"]) for c in ch} == {
        (b, "rotation") for b in range(anim.num_bones)
    } | {(0, "translation")}
    assert all(s["interpolation"] == "LINEAR" for s in doc["animations"][0]["samplers"])
    for smp in doc["animations"][0]["samplers"]:
        for acc in (doc["accessors"][smp["input"]], doc["accessors"][smp["output"]]):
            assert "min" in acc and "max" in acc
    time_acc = doc["accessors"][doc["animations"][0]["samplers"][0]["input"]]
    assert time_acc["min"] == [0.0]
    assert time_acc["max"][0] == pytest.approx((anim.num_frames - 1) / anim.fps, rel=1e-6)
    assert doc["animations"][0]["extras"] == {"fps": 30.0}


def test_inverse_bind_matrices_are_inverse_rest_world(anim, tmp_path):
    out = tmp_path / "a.glb"
    formats.write(anim, out)
    data = out.read_bytes()
    doc = _glb_json(data)
    g, buffers = gltf._load(data, None, "a.glb")
    ibm = gltf._accessor(g, buffers, doc["skins"][0]["inverseBindMatrices"], "a.glb").reshape(-1, 4, 4)
    ibm = np.transpose(ibm, (0, 2, 1))  # stored column-major
    rest = world_matrices(anim, rest=True)
    np.testing.assert_allclose(ibm @ rest, np.broadcast_to(np.eye(4), rest.shape), atol=1e-5)


def test_only_moving_joints_get_rotation_channels(make_anim):
    a = make_anim(frames=10)
    a.rotations[:, 3] = a.rest_rotations[3]  # a leaf that never moves
    doc = _glb_json(gltf.write_glb(a))
    targets = {c["target"]["node"] for c in doc["animations"][0]["channels"] if c["target"]["path"] == "rotation"}
    assert 3 not in targets and 4 in targets
    back = gltf.read_gltf(gltf.write_glb(a))
    np.testing.assert_allclose(back.rotations[:, 3], np.broadcast_to(a.rest_rotations[3], (10, 4)), atol=1e-7)


@pytest.mark.parametrize("ext", [".glb", ".gltf"])
def test_reader_gives_back_the_animation(tmp_path, anim, same_animation, ext):
    out = tmp_path / f"a{ext}"
    written = formats.write(anim, out)
    assert written[0] == out and (ext == ".glb" or written[1] == tmp_path / "a.bin")
    back = formats.read(out)
    same_animation(back, anim, rot_tol=1e-5, pos_tol=1e-5)


def test_quaternion_signs_are_continuous(anim):
    flipped = anim.rotations.copy()
    flipped[1::2] *= -1  # same rotations, alternating signs
    anim.rotations = flipped
    back = gltf.read_gltf(gltf.write_glb(anim))
    dots = np.sum(back.rotations[1:] * back.rotations[:-1], axis=-1)
    assert np.all(dots > 0)


def test_same_input_gives_identical_bytes(tmp_path, make_anim):
    for name in ("one", "two"):
        formats.write(make_anim(seed=3), tmp_path / f"{name}.glb")
        formats.write(make_anim(seed=3), tmp_path / f"{name}.gltf")
    assert (tmp_path / "one.glb").read_bytes() == (tmp_path / "two.glb").read_bytes()
    assert (tmp_path / "one.bin").read_bytes() == (tmp_path / "two.bin").read_bytes()
    assert (tmp_path / "one.gltf").read_bytes().replace(b"one.bin", b"two.bin") == (tmp_path / "two.gltf").read_bytes()


def test_gltf_has_no_unit_or_axis_choice(tmp_path, anim):
    with pytest.raises(FormatError, match="metres"):
        formats.write(anim, tmp_path / "a.glb", units="cm")
    with pytest.raises(FormatError, match="Y up"):
        formats.write(anim, tmp_path / "a.gltf", up_axis="Z")
    assert list(tmp_path.iterdir()) == []


def test_body_mesh_is_closed_outward_and_rigid(anim):
    body = body_mesh(anim)
    tri = body.indices.reshape(-1, 3)
    p = body.positions.astype(np.float64)
    # every edge is shared by exactly two triangles, in opposite directions: closed and consistently wound
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    fwd = {tuple(e) for e in edges.tolist()}
    assert len(fwd) == len(edges) and all((b, a) in fwd for a, b in fwd)
    # outward: each face normal points away from the axis of its capsule (its bone segment)
    n = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    centre = p[tri].mean(axis=1)
    rest = world_matrices(anim, rest=True)[:, :3, 3]
    per = len(p) // (anim.num_bones - 1)
    cap = tri[:, 0] // per
    seg_a = rest[anim.parents[1:]][cap]
    seg_d = (rest[1:] - rest[anim.parents[1:]])[cap]
    s = np.clip(np.sum((centre - seg_a) * seg_d, -1) / np.sum(seg_d * seg_d, -1), 0, 1)
    radial = centre - (seg_a + s[:, None] * seg_d)
    assert np.all(np.sum(n * radial, axis=-1) > 0)
    assert set(body.joints.tolist()) <= set(range(anim.num_bones))
    np.testing.assert_allclose(np.linalg.norm(body.normals, axis=-1), 1.0, atol=1e-6)


def _from_dict(doc: dict):
    import warnings

    import pygltflib

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pygltflib.GLTF2.from_dict(doc)


@pytest.mark.parametrize("mesh", [True, False])
def test_documents_are_decoded_as_pygltflib_decodes_them(tmp_path, anim, mesh):
    """The reader builds pygltflib's document field by field (``formats._gltf_doc.document``). For
    our files, a scene trimesh wrote (vertex colours), and documents it leaves to
    ``GLTF2.from_dict`` (keys pygltflib does not know), the result equals ``from_dict``'s."""
    import trimesh

    out = tmp_path / "a.glb"
    formats.write(anim, out, mesh=mesh)
    ours = _glb_json(out.read_bytes())
    box = trimesh.creation.box()
    box.visual.vertex_colors = [255, 0, 0, 255]
    theirs = _glb_json(trimesh.Scene([box, trimesh.creation.icosphere()]).export(file_type="glb"))
    for doc in (ours, theirs):
        _gltf_doc._decode(_gltf_doc.g.GLTF2, doc)  # the fast path takes them (raises otherwise)
        assert _gltf_doc.document(doc) == _from_dict(doc)
    odd = json.loads(json.dumps(ours))
    odd["nodes"][0]["notAglTFKey"] = 1
    other = json.loads(json.dumps(theirs))
    other["asset"]["notAglTFKey"] = "x"
    for doc in (odd, other):
        with pytest.raises(_gltf_doc._Unusual):
            _gltf_doc._decode(_gltf_doc.g.GLTF2, doc)
        assert _gltf_doc.document(doc) == _from_dict(doc)
