"""formats._usd_common: what the USD writer/reader and the stage authoring share."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf

from mocanet_anim.errors import FormatError
from mocanet_anim.formats import _usd_common as common
from mocanet_anim.formats import registry, usd


def test_extensions_are_the_registrys_usd_format():
    assert registry.format_for("a.usda").extensions == common.USD_EXTENSIONS
    assert common.LAYER_EXTENSIONS == (".usda", ".usdc", ".usd")
    assert usd.joint_tokens is common.joint_tokens and usd.METERS_PER_UNIT is common.METERS_PER_UNIT


def test_edge_transform():
    k, axes, q = common.edge_transform("cm", "Z")
    assert k == 100.0
    np.testing.assert_allclose(axes @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-15)  # Y up becomes Z up
    np.testing.assert_allclose(q, [np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])
    k, axes, _ = common.edge_transform("m", "Y")
    assert k == 1.0 and np.array_equal(axes, np.eye(3))
    with pytest.raises(FormatError, match="unknown units 'ft'"):
        common.edge_transform("ft", "Y")
    with pytest.raises(FormatError, match="unknown up axis 'X'"):
        common.edge_transform("m", "X")


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_exported_layer_bytes(tmp_path, suffix):
    layer = Sdf.Layer.CreateAnonymous("x.usda")
    Sdf.CreatePrimInLayer(layer, "/Root")
    data = common.exported_layer_bytes(layer, suffix)
    assert data.startswith(b"#usda" if suffix == ".usda" else b"PXR-USDC")
    out = tmp_path / f"x{suffix}"
    assert layer.Export(str(out), args={"format": "usda" if suffix == ".usda" else "usdc"})
    assert out.read_bytes() == data  # the same bytes as exporting to the file itself


def test_forget_cached_layer_reloads_a_rewritten_file(tmp_path):
    path = tmp_path / "a.usda"
    layer = Sdf.Layer.CreateNew(str(path))
    Sdf.CreatePrimInLayer(layer, "/A")
    layer.Save()
    path.write_text('#usda 1.0\ndef "B"\n{\n}\n')
    common.forget_cached_layer(path)
    assert layer.GetPrimAtPath("/B") and not layer.GetPrimAtPath("/A")
