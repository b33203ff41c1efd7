"""Fuzzing every reader (issue #20): whatever the bytes, a reader returns or raises a MocanetError.

Property-based tests with a fixed seed (``@seed``, and ``derandomize`` under the "ci" profile) and
a bounded number of examples per reader (:data:`EXAMPLES`; the whole file runs in well under a
minute on two cores). Each example starts from a valid file the toolkit writes (or a hand-written
one) and applies random hostile edits: numbers replaced by 1e308, nan, -1, 2**40...; tokens,
lines and braces deleted or doubled; bytes flipped; the file cut short. Numpy RuntimeWarnings are
turned into errors, so one reaching the user would fail the test too.
"""

from __future__ import annotations

import json
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from mocanet_anim.errors import MocanetError

#: examples per reader (stated in the issue's report)
EXAMPLES = {
    "bvh": 150,
    "gltf": 100,
    "glb": 100,
    "usda": 40,
    "npz": 150,
    "rig_toml": 80,
    "map_toml": 80,
    "model": 60,
}

HOSTILE = [
    "1e308",
    "-1e308",
    "1e30",
    "nan",
    "inf",
    "-inf",
    "0",
    "-0",
    "-1",
    "1e-320",
    "99999999999999999999",
    "",
    "{",
    "}",
    "[",
    "]",
    '"',
    "\x00",
    "é",
    "ROOT",
    "JOINT",
    "End",
    "CHANNELS",
    "MOTION",
    "Frames:",
    "3000",
    "=",
    "..",
    "/etc/passwd",
    "../../dev/zero",
]
HOSTILE_JSON = [
    -1,
    0,
    1,
    2**31,
    2**40,
    1e308,
    -1e308,
    0.5,
    None,
    True,
    "",
    "x",
    "/etc/passwd",
    "../../../../dev/zero",
    "data:,",
    "data:application/octet-stream;base64,@@@",
    [],
    {},
    [0],
    {"uri": 5},
    "SCALAR",
    "VEC4",
    "MAT4",
    5126,
    5121,
]


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory) -> Path:
    """One folder for every example's file (pytest removes it with its other temporary folders)."""
    return tmp_path_factory.mktemp("fuzz")


SETTINGS = {
    "deadline": None,
    "database": None,
    "derandomize": True,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
}

edits = st.lists(
    st.tuples(
        st.sampled_from(["replace", "delete", "double", "insert", "cut"]),
        st.integers(0, 10**6),
        st.sampled_from(HOSTILE),
    ),
    min_size=1,
    max_size=6,
)


def mutate_tokens(text: str, ops: list[tuple[str, int, str]]) -> str:
    """Apply token-level hostile edits to ``text`` (whitespace-separated tokens, lines kept)."""
    lines = [ln.split(" ") for ln in text.split("\n")]
    for op, pos, value in ops:
        if op == "cut":
            flat = "\n".join(" ".join(ln) for ln in lines)
            flat = flat[: pos % (len(flat) + 1)]
            lines = [ln.split(" ") for ln in flat.split("\n")]
            continue
        li = pos % len(lines)
        line = lines[li]
        ti = (pos // len(lines)) % max(len(line), 1)
        if op == "replace" and line:
            line[ti] = value
        elif op == "delete":
            if pos % 2 and line:
                del line[ti]
            else:
                del lines[li]
                if not lines:
                    lines = [[""]]
        elif op == "double":
            lines.insert(li, list(line))
        elif op == "insert":
            line.insert(ti, value)
    return "\n".join(" ".join(ln) for ln in lines)


def _only_mocanet_errors(fn, *args):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        try:
            fn(*args)
        except MocanetError:
            pass


# --------------------------------------------------------------------------------------------
# BVH


BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 90 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head
    {
      OFFSET 0 20 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 10 0
      }
    }
  }
  JOINT LeftUpLeg
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 0 1 2 3 4 5 6 7 8 9
1 90 0 0 10 0 1 2 3 4 5 6 7 8 9
2 90 0 0 20 0 1 2 3 4 5 6 7 8 9
"""


@seed(20)
@settings(max_examples=EXAMPLES["bvh"], **SETTINGS)
@given(ops=edits)
def test_bvh_reader(ops, fuzz_dir):
    from mocanet_anim.formats.bvh import read_bvh
    from mocanet_anim.formats.bvh_read import bvh_to_animation

    path = fuzz_dir / "f.bvh"
    path.write_text(mutate_tokens(BVH, ops), encoding="utf-8")

    def read(p):
        bvh_to_animation(read_bvh(p))

    _only_mocanet_errors(read, path)


# --------------------------------------------------------------------------------------------
# glTF (JSON) and GLB


@pytest.fixture(scope="module")
def gltf_seed(tmp_path_factory):
    from _fixtures_formats import synthetic_animation

    from mocanet_anim import formats

    folder = tmp_path_factory.mktemp("fuzz-gltf")
    anim = synthetic_animation(frames=4)
    formats.write(anim, folder / "a.gltf", mesh=False)
    formats.write(anim, folder / "a.glb", mesh=False)
    doc = json.loads((folder / "a.gltf").read_text())
    # the buffer inline, so every example is one self-contained file
    import base64

    blob = (folder / "a.bin").read_bytes()
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    return doc, (folder / "a.glb").read_bytes()


def _json_paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _json_paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _json_paths(v, (*prefix, i))


def _set(doc, path, value):
    node = doc
    for k in path[:-1]:
        node = node[k]
    if path:
        node[path[-1]] = value


@seed(20)
@settings(max_examples=EXAMPLES["gltf"], **SETTINGS)
@given(picks=st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(HOSTILE_JSON)), min_size=1, max_size=4))
def test_gltf_reader(gltf_seed, picks, fuzz_dir):
    from mocanet_anim import formats

    doc = json.loads(json.dumps(gltf_seed[0]))
    for pos, value in picks:
        paths = [p for p in _json_paths(doc) if p]
        _set(doc, paths[pos % len(paths)], json.loads(json.dumps(value)))
    path = fuzz_dir / "f.gltf"
    path.write_text(json.dumps(doc))
    _only_mocanet_errors(formats.inspect, path)  # reads the file, then summarises it


@seed(20)
@settings(max_examples=EXAMPLES["glb"], **SETTINGS)
@given(
    flips=st.lists(st.tuples(st.integers(0, 10**7), st.integers(0, 255)), max_size=8),
    cut=st.one_of(st.none(), st.integers(0, 10**7)),
    header=st.one_of(st.none(), st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1))),
)
def test_glb_reader(gltf_seed, flips, cut, header, fuzz_dir):
    from mocanet_anim import formats

    data = bytearray(gltf_seed[1])
    for pos, byte in flips:
        data[pos % len(data)] = byte
    if header is not None:  # declared total length and JSON chunk length
        struct.pack_into("<I", data, 8, header[0])
        struct.pack_into("<I", data, 12, header[1])
    if cut is not None:
        data = data[: cut % (len(data) + 1)]
    path = fuzz_dir / "f.glb"
    path.write_bytes(bytes(data))
    _only_mocanet_errors(formats.read, path)


# --------------------------------------------------------------------------------------------
# USD (usda text)


@pytest.fixture(scope="module")
def usda_seed(tmp_path_factory):
    from _fixtures_formats import synthetic_animation

    from mocanet_anim import formats

    folder = tmp_path_factory.mktemp("fuzz-usd")
    formats.write(synthetic_animation(frames=3), folder / "a.usda", mesh=False)
    return (folder / "a.usda").read_text()


@seed(20)
@settings(max_examples=EXAMPLES["usda"], **SETTINGS)
@given(ops=edits)
def test_usda_reader(usda_seed, ops, fuzz_dir):
    from mocanet_anim import formats

    text = mutate_tokens(usda_seed, ops)
    if not text.startswith("#usda"):
        text = "#usda 1.0\n" + text
    path = fuzz_dir / "f.usda"
    path.write_text(text, encoding="utf-8")
    _only_mocanet_errors(formats.read, path)


# --------------------------------------------------------------------------------------------
# npz: pose tracks, 3D joints, animations

KEYS = [
    "keypoints",
    "confidence",
    "fps",
    "image_size",
    "joint_names",
    "joints",
    "parents",
    "rest_translations",
    "rest_rotations",
    "rotations",
    "root_translation",
    "landmarks_3d",
]
FILLS = [0.0, 1.0, -1.0, 1e308, -1e308, np.nan, np.inf, 1e-320, 2.0**40, 0.5]
SHAPES = [(), (1,), (2,), (15,), (3, 15), (3, 15, 2), (3, 15, 3), (2, 3), (3, 2, 4), (3, 3), (0,), (0, 15, 2), (4,)]


@st.composite
def npz_arrays(draw):
    arrays = {}
    for key in draw(st.lists(st.sampled_from(KEYS), min_size=1, max_size=8, unique=True)):
        kind = draw(st.sampled_from(["float", "int", "str", "bool"]))
        shape = draw(st.sampled_from(SHAPES))
        if kind == "str":
            arrays[key] = np.full(shape, draw(st.sampled_from(["nose", "", "Hips", "é", "x" * 40])))
        elif kind == "int":
            arrays[key] = np.full(shape, draw(st.sampled_from([-2, -1, 0, 1, 14, 2**40])), dtype=np.int64)
        elif kind == "bool":
            arrays[key] = np.zeros(shape, bool)
        else:
            dtype = draw(st.sampled_from([np.float32, np.float64]))
            with np.errstate(over="ignore"):  # 1e308 as float32 is inf: a hostile value too
                arr = np.full(shape, draw(st.sampled_from(FILLS)), dtype=dtype)
                if arr.size:
                    arr.flat[draw(st.integers(0, arr.size - 1))] = draw(st.sampled_from(FILLS))
            arrays[key] = arr
    return arrays


@seed(20)
@settings(max_examples=EXAMPLES["npz"], **SETTINGS)
@given(arrays=npz_arrays(), as_bytes=st.one_of(st.none(), st.binary(max_size=64)))
def test_npz_readers(arrays, as_bytes, fuzz_dir):
    from mocanet_anim.types import Animation, Joints3D, PoseTrack2D, load_any

    path = fuzz_dir / "f.npz"
    if as_bytes is not None:
        path.write_bytes(as_bytes)
    else:
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
    for reader in (load_any, PoseTrack2D.load, Joints3D.load, Animation.load):
        _only_mocanet_errors(reader, path)


# --------------------------------------------------------------------------------------------
# rig TOML and --map TOML


@pytest.fixture(scope="module")
def rig_seed():
    from mocanet_anim.rigs import loading

    folder = Path(loading.__file__).parent / "data"
    return (folder / "canonical.toml").read_text()


@seed(20)
@settings(max_examples=EXAMPLES["rig_toml"], **SETTINGS)
@given(ops=edits)
def test_rig_toml_reader(rig_seed, ops, fuzz_dir):
    from mocanet_anim.rigs import load_rig

    path = fuzz_dir / "rig.toml"
    path.write_text(mutate_tokens(rig_seed, ops), encoding="utf-8")
    _only_mocanet_errors(load_rig, path)


MAP = """[map]
hips = "Hips"
spine = "Spine"
head = "Head"
l_upper_arm = "LeftArm"
"""


@seed(20)
@settings(max_examples=EXAMPLES["map_toml"], **SETTINGS)
@given(ops=edits)
def test_map_toml_reader(ops, fuzz_dir):
    from mocanet_anim.rigs.mapping import read_mapping_toml

    path = fuzz_dir / "map.toml"
    path.write_text(mutate_tokens(MAP, ops), encoding="utf-8")
    _only_mocanet_errors(read_mapping_toml, path)


# --------------------------------------------------------------------------------------------
# model files (safetensors header)

DTYPES = ["F32", "F16", "I64", "U8", "BOOL", "F64", "XX", "", 5]


@st.composite
def safetensors_bytes(draw):
    header = {}
    for i in range(draw(st.integers(0, 3))):
        shape = draw(st.lists(st.sampled_from([0, 1, 2, 6, 2**31, -1]), max_size=3))
        a = draw(st.sampled_from([0, 1, 8, 2**40, -1]))
        b = draw(st.sampled_from([0, 4, 8, 16, 2**40]))
        header[draw(st.sampled_from([f"t{i}", "encoder.weight", "stats.mean", "__metadata__"]))] = {
            "dtype": draw(st.sampled_from(DTYPES)),
            "shape": shape,
            "data_offsets": [a, b],
        }
    if draw(st.booleans()):
        header["__metadata__"] = draw(st.sampled_from([{"format": "pt"}, {"config": "{"}, {"x": 5}, "str"]))
    text = json.dumps(header).encode()
    declared = draw(st.sampled_from([len(text), len(text) + 7, 2**40, 0, 3]))
    body = draw(st.binary(max_size=32))
    return struct.pack("<Q", declared) + text + body


@seed(20)
@settings(max_examples=EXAMPLES["model"], **SETTINGS)
@given(data=safetensors_bytes())
def test_model_reader(data, fuzz_dir):
    from mocanet_anim.model.net import load_model

    path = fuzz_dir / "m.safetensors"
    path.write_bytes(data)
    _only_mocanet_errors(load_model, path)
