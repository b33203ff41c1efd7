"""formats.usd_skeleton: matching an animation's bones to a Skeleton's joints, the checks of the options."""

from __future__ import annotations

import pytest
from pxr import Sdf, Usd

from mocanet_anim.errors import FormatError, InputError
from mocanet_anim.formats import usd, usd_author, usd_skeleton


def test_joint_keys_ignore_mixamo_prefixes_and_case():
    assert usd.joint_key("mixamorig:LeftArm") == "leftarm"
    assert usd.joint_key("mixamorig1_LeftArm") == "leftarm"
    assert usd.joint_key("MIXAMORIG12:LeftArm") == "leftarm"
    assert usd.joint_key("Hips/Spine/mixamorig_LeftArm") == "leftarm"
    assert usd.joint_key("rig:LeftArm") == "leftarm"


def test_joint_key_is_the_one_usd_author_and_usd_export():
    assert usd.joint_key is usd_skeleton.joint_key is usd_author.joint_key


def test_check_time_and_names():
    assert usd_skeleton.check_time("2", 0.5) == (2.0, 0.5)
    for off, scale in ((float("inf"), 1.0), (0.0, 0.0), (0.0, -1.0), ("x", 1.0)):
        with pytest.raises(InputError):
            usd_skeleton.check_time(off, scale)
    assert usd_skeleton.check_name("take", "walk_2") == "walk_2"
    with pytest.raises(InputError, match="not a valid USD name"):
        usd_skeleton.check_name("take", "2walk")


def test_check_editable_and_as_stage():
    layer = Sdf.Layer.CreateAnonymous("a.usda")
    stage, target = usd_skeleton.as_stage(layer)
    assert isinstance(stage, Usd.Stage) and target.GetLayer() == layer
    layer.SetPermissionToEdit(False)
    with pytest.raises(FormatError, match="read-only"):
        usd_skeleton.check_editable(layer)
    with pytest.raises(InputError, match="Usd.Stage or Sdf.Layer"):
        usd_skeleton.as_stage("shot.usda")


def test_listed_shortens_long_lists():
    names = [f"j{i}" for i in range(15)]
    assert usd_skeleton.listed(names[:2]) == "j0, j1"
    assert usd_skeleton.listed(names).endswith("j11 and 3 more")
