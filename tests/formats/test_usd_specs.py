"""formats.usd_specs: Sdf spec writing on one layer (SkelAnimation, binding, takes, time range)."""

from __future__ import annotations

import numpy as np
from pxr import Sdf

from mocanet_anim.formats import usd_specs


def test_animation_spec_and_binding():
    layer = Sdf.Layer.CreateAnonymous("a.usda")
    trans = np.zeros((3, 2, 3))
    rots = np.tile([1.0, 0.0, 0.0, 0.0], (3, 2, 1))
    usd_specs.write_animation_spec(
        layer, Sdf.Path("/Char/Skel/Anim"), ["Hips", "Hips/Spine"], trans, rots, np.array([0.0, 0.8, 1.6])
    )
    spec = layer.GetPrimAtPath("/Char/Skel/Anim")
    assert spec.typeName == "SkelAnimation" and spec.specifier == Sdf.SpecifierDef
    assert layer.GetPrimAtPath("/Char").specifier == Sdf.SpecifierOver
    assert list(layer.ListTimeSamplesForPath("/Char/Skel/Anim.rotations")) == [0.0, 0.8, 1.6]
    usd_specs.bind_animation(layer, Sdf.Path("/Char/Skel"), Sdf.Path("/Char/Skel/Anim"))
    usd_specs.bind_animation(layer, Sdf.Path("/Char/Skel"), Sdf.Path("/Char/Skel/Anim"))  # once only
    skel = layer.GetPrimAtPath("/Char/Skel")
    assert list(skel.GetInfo("apiSchemas").prependedItems) == ["SkelBindingAPI"]
    rel = skel.relationships["skel:animationSource"]
    assert list(rel.targetPathList.explicitItems) == [Sdf.Path("/Char/Skel/Anim")]


def test_take_specs_put_both_inside_the_variant():
    layer = Sdf.Layer.CreateAnonymous("a.usda")
    holder = Sdf.Path("/Char/Skel")
    anim, skel = usd_specs.take_specs(layer, holder, holder.AppendChild("Anim"), holder, "take", "walk", True)
    assert str(anim) == "/Char/Skel{take=walk}Anim" and str(skel) == "/Char/Skel{take=walk}"
    spec = layer.GetPrimAtPath(holder)
    assert spec.variantSelections["take"] == "walk" and "walk" in spec.variantSets["take"].variants
    usd_specs.take_specs(layer, holder, holder, holder, "take", "run", False)
    assert spec.variantSelections["take"] == "walk"
    assert sorted(spec.variantSets["take"].variants.keys()) == ["run", "walk"]


def test_widen_time_range():
    layer = Sdf.Layer.CreateAnonymous("a.usda")
    usd_specs.widen_time_range(layer, 10.0, 20.0)
    assert (layer.startTimeCode, layer.endTimeCode) == (10.0, 20.0)
    usd_specs.widen_time_range(layer, 15.0, 30.0)
    assert (layer.startTimeCode, layer.endTimeCode) == (10.0, 30.0)
    usd_specs.widen_time_range(layer, 0.0, 5.0)
    assert (layer.startTimeCode, layer.endTimeCode) == (0.0, 30.0)
