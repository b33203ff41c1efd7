"""What the USD file writer/reader (:mod:`.usd`) and the stage authoring (:mod:`.usd_author`) share.

* the extensions of USD files, and of those that are plain layers (a ``.usdz`` is a package);
* the edge transform from the toolkit's frame (metres, Y up) to a stage's ``metersPerUnit`` and
  ``upAxis`` (a Z-up stage turns the character +90° about X);
* joint path tokens built from rig names;
* exporting a layer to bytes, and forgetting a layer this process has cached.

``pxr`` is imported inside the functions that need it, so importing the format layer (a BVH or
glTF job, Blender's own Python) does not load usd-core.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim.errors import FormatError

#: Extensions of USD files: text, crate, package, and ``.usd`` (crate or text; read, written as crate).
USD_EXTENSIONS: tuple[str, ...] = (".usda", ".usdc", ".usdz", ".usd")
#: USD files that are one layer (an animation layer can be saved as one): every USD kind but the package.
LAYER_EXTENSIONS: tuple[str, ...] = tuple(e for e in USD_EXTENSIONS if e != ".usdz")
#: ``metersPerUnit`` of each length unit the writers accept.
METERS_PER_UNIT = {"m": 1.0, "cm": 0.01}
#: Turns the toolkit's Y-up frame into a Z-up one (+90° about X): (x, y, z) -> (x, -z, y).
Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
Y_TO_Z_QUAT = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])


def joint_tokens(names: tuple[str, ...] | list[str], parents: np.ndarray) -> list[str]:
    """USD joint path tokens (``Hips``, ``Hips/Spine`` …) from rig names and parents.

    The part up to the last ``:`` (a namespace such as ``mixamorig:``) is dropped and any other
    character that is not a letter, digit or ``_`` becomes ``_``; siblings that collide get a suffix.
    """
    elems: list[str] = []
    taken: dict[int, set[str]] = {}
    for i, name in enumerate(names):
        base = re.sub(r"[^A-Za-z0-9_]", "_", name.rsplit(":", 1)[-1]) or "joint"
        if base[0].isdigit():
            base = "_" + base
        siblings = taken.setdefault(int(parents[i]), set())
        elem, k = base, 1
        while elem in siblings:
            elem, k = f"{base}_{k}", k + 1
        siblings.add(elem)
        elems.append(elem)
    paths: list[str] = []
    for i, p in enumerate(parents.tolist()):
        paths.append(elems[i] if p < 0 else f"{paths[p]}/{elems[i]}")
    return paths


def edge_transform(units: str, up_axis: str) -> tuple[float, np.ndarray, np.ndarray]:
    """(length factor, 3x3 axis change, axis-change quaternion) from the toolkit frame to the file's."""
    if units not in METERS_PER_UNIT:
        raise FormatError(f"USD: unknown units '{units}'; use m or cm")
    if up_axis not in ("Y", "Z"):
        raise FormatError(f"USD: unknown up axis '{up_axis}'; use Y or Z")
    k = 1.0 / METERS_PER_UNIT[units]
    if up_axis == "Z":
        return k, Y_TO_Z, Y_TO_Z_QUAT
    return k, np.eye(3), np.array([1.0, 0.0, 0.0, 0.0])


def forget_cached_layer(path: Path) -> None:
    """Reload ``path`` if this process already holds its layer (the file may have been rewritten)."""
    from pxr import Sdf

    layer = Sdf.Layer.Find(str(path))
    if layer is not None:
        layer.Reload(force=True)


def exported_layer_bytes(layer: Any, suffix: str) -> bytes | None:
    """The bytes of ``layer`` saved as a ``suffix`` file (text for ``.usda``, crate otherwise).

    usd-core exports only to disk: the layer goes through a private temporary folder. ``None``
    when the export reports failure; ``Tf.ErrorException`` and ``OSError`` pass through.
    """
    with tempfile.TemporaryDirectory(prefix="mocanet-usd-") as tmp:
        file = Path(tmp) / f"layer{suffix}"
        if not layer.Export(str(file), args={"format": "usda" if suffix.lower() == ".usda" else "usdc"}):
            return None
        return file.read_bytes()
