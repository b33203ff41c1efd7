"""The Rig dataclass: the feet, the floor its rest pose stands on, rest heights above it."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import skeleton
from mocanet_anim.rigs import list_rigs, load_rig

FEET = {
    "mixamo": (
        ("mixamorig:RightFoot", "mixamorig:RightToeBase", "mixamorig:RightToe_End"),
        ("mixamorig:LeftFoot", "mixamorig:LeftToeBase", "mixamorig:LeftToe_End"),
    ),
    "ue5_mannequin": (("foot_r", "ball_r"), ("foot_l", "ball_l")),
    "smpl": (("right_ankle", "right_foot"), ("left_ankle", "left_foot")),
    "canonical": (("r_ankle",), ("l_ankle",)),
}


@pytest.mark.parametrize("name", list_rigs())
def test_feet_are_the_ankle_bone_and_the_bones_below_it(name):
    rig = load_rig(name)
    got = tuple(tuple(rig.bone_names[b] for b in chain) for chain in rig.feet())
    assert got == FEET[name]
    for j, chain in zip((skeleton.R_ANKLE, skeleton.L_ANKLE), rig.feet()):
        assert rig.sites[j].bones[0] == chain[0]


@pytest.mark.parametrize(
    ("name", "ankle", "lowest"), [("mixamo", 0.09, 0.025), ("ue5_mannequin", 0.09, 0.0), ("smpl", 0.08, 0.02)]
)
def test_the_builtins_stand_on_y_zero(name, ankle, lowest):
    rig = load_rig(name)
    assert rig.rest_floor() == 0.0
    assert rig.rest_ankle_height() == pytest.approx(ankle, abs=1e-9)
    assert rig.rest_heights().min() == pytest.approx(lowest, abs=1e-9)


def test_a_rig_centred_on_its_hips_stands_on_its_lowest_joint():
    rig = load_rig("mixamo")
    low = load_rig("mixamo")
    low.offsets[0, 1] -= 1.0  # hips at the origin, the toes 0.975 m below it
    low._cache.clear()
    assert low.rest_floor() == pytest.approx(-0.975)
    np.testing.assert_allclose(low.rest_heights(), rig.rest_heights() - 0.025, atol=1e-12)  # its toes on it
    assert low.rest_ankle_height() == pytest.approx(0.09 - 0.025)
    high = load_rig("mixamo")
    high.offsets[0, 1] += 1.0  # modelled 1 m up in the air
    high._cache.clear()
    assert high.rest_floor() == pytest.approx(1.025)
