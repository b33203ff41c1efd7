"""Binary FBX node records: the container layer of the FBX writer (no scene semantics here).

Why written by hand: PyPI has no maintained FBX *writer* for Python (``ufbx``/``pufbx`` read only;
Autodesk's FBX SDK bindings are not on PyPI and cannot be installed here; Assimp's exporter writes
FBX but would need its own scene model and a native library). The binary container is small and is
documented by the readers that parse it (Blender's ``io_scene_fbx/encode_bin.py`` and
``parse_fbx.py``, ufbx, Assimp's ``FBXBinaryTokenizer.cpp``):

* header: ``b"Kaydara FBX Binary  \\x00\\x1a\\x00"`` and a little-endian uint32 version (7400 here);
* a *node record*: ``end_offset``, ``num_properties``, ``property_list_len`` (uint32 each before
  version 7500), a uint8 name length and the name, the properties, then the nested records
  followed by a 13-byte null record. A node with no nested records and no properties also ends in
  a null record (what the FBX SDK and Blender write); ``AnimationStack``/``AnimationLayer`` always do;
* a property: one type-code byte then its data -- ``Y`` int16, ``C`` bool, ``I`` int32,
  ``F`` float32, ``D`` float64, ``L`` int64, ``S`` string / ``R`` raw (uint32 length + bytes), and
  arrays ``i l f d b`` (uint32 count, uint32 encoding 0 = raw or 1 = zlib, uint32 byte length, data);
* arrays of at least :data:`COMPRESS_MIN_BYTES` are zlib-compressed, except those wrapped in
  :class:`Plain` (key values, which barely compress);
* after the top-level records a null record and the footer (a fixed 16-byte id, padding to a
  multiple of 16, the version, 120 zero bytes and a fixed 16-byte magic).

Everything is built in memory as a list of byte strings; the output depends only on the input
(zlib at a fixed level, no time stamps; the file id and creation time are the fixed values
Blender's exporter also writes, which the FBX SDK accepts together with the footer id).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

VERSION = 7400
HEAD_MAGIC = b"Kaydara FBX Binary\x20\x20\x00\x1a\x00"
#: FileId / CreationTime / footer id: a consistent, fixed triple (as Blender writes; no clock, no randomness)
FILE_ID = b"\x28\xb3\x2a\xeb\xb6\x24\xcc\xc2\xbf\xc8\xb0\x2a\xa9\x2b\xfc\xf1"
CREATION_TIME = "1970-01-01 10:00:00:000"
FOOT_ID = b"\xfa\xbc\xab\x09\xd0\xc8\xd4\x66\xb1\x76\xfb\x83\x1c\xf7\x26\x7e"
FOOT_MAGIC = b"\xf8\x5a\x8c\x6a\xde\xf5\xd9\x7e\xec\xe9\x0c\xe3\x75\x8f\x29\x0b"
_NULL_RECORD = b"\0" * 13
_ALWAYS_NULL_RECORD = {"AnimationStack", "AnimationLayer"}
#: arrays at least this many bytes long are zlib-compressed (level 1: fast, and deterministic)
COMPRESS_MIN_BYTES = 128
ZLIB_LEVEL = 1


class I64(int):
    """An int written as an FBX ``L`` (int64) property; a plain ``int`` is written as ``I`` (int32)."""


class I16(int):
    """An int written as an FBX ``Y`` (int16) property."""


class F32(float):
    """A float written as an FBX ``F`` (float32) property; a plain ``float`` is written as ``D``."""


class Encoded(bytes):
    """A property already encoded by :func:`encode_property` (to share one compressed array)."""


class Raw(bytes):
    """Bytes written as an FBX ``R`` (raw) property."""


_ARRAY_CODES = {
    np.dtype(np.int32): b"i",
    np.dtype(np.int64): b"l",
    np.dtype(np.float32): b"f",
    np.dtype(np.float64): b"d",
    np.dtype(np.bool_): b"b",
}


class Plain:
    """An array written without compression (animation key values: float noise, zlib saves ~10 %)."""

    def __init__(self, array: np.ndarray) -> None:
        self.array = array


def _array(arr: np.ndarray, compress: bool = True) -> bytes:
    arr = np.ascontiguousarray(arr.reshape(-1))
    code = _ARRAY_CODES.get(arr.dtype)
    if code is None:
        raise TypeError(f"no FBX array type for dtype {arr.dtype}")
    data = arr.astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
    if compress and len(data) >= COMPRESS_MIN_BYTES:
        data = zlib.compress(data, ZLIB_LEVEL)
        return code + struct.pack("<3I", arr.size, 1, len(data)) + data
    return code + struct.pack("<3I", arr.size, 0, len(data)) + data


def encode_property(value: Any) -> bytes:
    """One property: its type-code byte and data (see the module docstring for the codes)."""
    if isinstance(value, Encoded):
        return bytes(value)
    if isinstance(value, np.ndarray):
        return _array(value)
    if isinstance(value, Plain):
        return _array(value.array, compress=False)
    if isinstance(value, bool):
        return b"C" + (b"\x01" if value else b"\x00")
    if isinstance(value, I64):
        return b"L" + struct.pack("<q", value)
    if isinstance(value, I16):
        return b"Y" + struct.pack("<h", value)
    if isinstance(value, int):
        return b"I" + struct.pack("<i", value)
    if isinstance(value, F32):
        return b"F" + struct.pack("<f", value)
    if isinstance(value, float):
        return b"D" + struct.pack("<d", value)
    if isinstance(value, Raw):
        return b"R" + struct.pack("<I", len(value)) + bytes(value)
    if isinstance(value, str):
        data = value.encode("utf-8")
        return b"S" + struct.pack("<I", len(data)) + data
    if isinstance(value, bytes):  # a string already encoded (e.g. holding the b"\x00\x01" separator)
        return b"S" + struct.pack("<I", len(value)) + value
    raise TypeError(f"no FBX property type for {type(value).__name__}")


@dataclass
class Node:
    """One FBX node record: a name, its properties and its nested records."""

    name: str
    props: list[Any] = field(default_factory=list)
    children: list[Node] = field(default_factory=list)

    def add(self, name: str, *props: Any) -> Node:
        """Append and return a child node ``name`` with ``props``."""
        child = Node(name, list(props))
        self.children.append(child)
        return child


def name_class(name: str, cls: str) -> bytes:
    """An object's name as the binary format stores it: ``name \\x00\\x01 class``."""
    return name.encode("utf-8") + b"\x00\x01" + cls.encode("ascii")


def _encode(node: Node, offset: int, out: list[bytes], is_last: bool) -> int:
    """Append ``node``'s record to ``out``, starting at absolute ``offset``; return the end offset."""
    name = node.name.encode("ascii")
    props = [encode_property(p) for p in node.props]
    props_len = sum(len(p) for p in props)
    header_at = len(out)
    out.append(b"")  # placeholder for the header, filled in once the end offset is known
    out.append(bytes((len(name),)) + name)
    out.extend(props)
    pos = offset + 13 + len(name) + props_len
    if node.children:
        last = len(node.children) - 1
        for i, child in enumerate(node.children):
            pos = _encode(child, pos, out, i == last)
        out.append(_NULL_RECORD)
        pos += 13
    elif (not node.props and not is_last) or node.name in _ALWAYS_NULL_RECORD:
        out.append(_NULL_RECORD)
        pos += 13
    out[header_at] = struct.pack("<3I", pos, len(props), props_len)
    return pos


def encode_document(top: list[Node]) -> bytes:
    """The whole binary file: header, the top-level records, the null record and the footer."""
    out: list[bytes] = [HEAD_MAGIC, struct.pack("<I", VERSION)]
    pos = len(HEAD_MAGIC) + 4
    for node in top:
        pos = _encode(node, pos, out, False)
    out.append(_NULL_RECORD)
    pos += 13
    out.append(FOOT_ID)
    out.append(b"\0" * 4)
    pos += 20
    pad = ((pos + 15) & ~15) - pos
    out.append(b"\0" * (pad or 16))
    out.append(struct.pack("<I", VERSION))
    out.append(b"\0" * 120)
    out.append(FOOT_MAGIC)
    data = b"".join(out)
    if pos + (pad or 16) + 4 + 120 + 16 != len(data) or pos > 0xFFFFFFFF:
        raise ValueError("FBX 7.4 offsets overflow (file over 4 GiB) or inconsistent record sizes")
    return data
