"""formats.bvh_data: BvhData built in code (no file), its forward kinematics and the units it infers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mocanet_anim.errors import InputError
from mocanet_anim.formats.bvh_data import UNIT_SCALE, BvhData, estimate_height, infer_units
from mocanet_anim.rigs.kinematics import world_pose


def _chain(frames: int = 4, scale: float = 1.0) -> BvhData:
    """root (6 channels) -> a (3 rotations) -> b (3 rotations) -> End Site; a 1.7-unit figure times ``scale``."""
    rng = np.random.default_rng(3)
    motion = np.concatenate([rng.normal(0, 5 * scale, (frames, 3)), rng.uniform(-90, 90, (frames, 9))], axis=1)
    rot = ("Zrotation", "Xrotation", "Yrotation")
    return BvhData(
        joint_names=("root", "a", "b"),
        parents=[-1, 0, 1],
        offsets=np.array([[0, 0, 0], [0, 0.85, 0], [0, 0.85, 0]]) * scale,
        channels=(("Xposition", "Yposition", "Zposition") + rot, rot, rot),
        end_site_parents=[2],
        end_site_offsets=np.array([[0, 0.68, 0]]) * scale,
        motion=motion,
        frame_time=1 / 30,
    )


def test_forward_kinematics_is_the_rig_layers_world_pose():
    data = _chain()
    pos, rot = data.forward_kinematics()
    local_t = np.stack([data.local_translations(j) for j in range(3)], axis=1)
    local_r = np.stack([data.local_rotations(j) for j in range(3)], axis=1)
    want_p, want_r = world_pose(data.parents, local_t, local_r, product="einsum")
    np.testing.assert_array_equal(pos, want_p)
    np.testing.assert_array_equal(rot, want_r)
    # by hand for the tip joint
    r0 = Rotation.from_euler("ZXY", data.motion[:, 3:6], degrees=True).as_matrix()
    r1 = Rotation.from_euler("ZXY", data.motion[:, 6:9], degrees=True).as_matrix()
    tip = (
        data.motion[:, :3]
        + np.einsum("fij,j->fi", r0, data.offsets[1])
        + np.einsum("fij,j->fi", r0 @ r1, data.offsets[2])
    )
    np.testing.assert_allclose(pos[:, 2], tip, atol=1e-12)


def test_partial_forward_kinematics_leaves_other_rows_nan():
    data = _chain()
    pos, rot = data.forward_kinematics(joints=[1])
    full, _ = data.forward_kinematics()
    np.testing.assert_array_equal(pos[:, :2], full[:, :2])
    assert np.isnan(pos[:, 2]).all() and np.isnan(rot[:, 1]).all() and np.isnan(rot[:, 2]).all()
    _, rot = data.forward_kinematics(joints=[1], rotations_of=[1])
    assert np.isfinite(rot[:, 1]).all()


def test_end_sites_and_frame_subsets():
    data = _chain(frames=6)
    pos = data.world_positions(end_sites=True)
    assert pos.shape == (6, 4, 3)
    np.testing.assert_array_equal(data.world_positions(frames=slice(2, 4)), data.world_positions()[2:4])
    assert data.fps == 30.0 and data.num_channels == 12 and data.index("b") == 2


@pytest.mark.parametrize(("scale", "units"), [(1.0, "m"), (100.0, "cm"), (1000.0, "mm"), (1 / 0.0254, "in")])
def test_units_follow_the_figure_size(scale, units):
    data = _chain(scale=scale)
    assert estimate_height(data) == pytest.approx(scale * (0.85 + 0.85 + 0.68) / 1.4)
    assert infer_units(estimate_height(data)) == units
    assert data.with_units(units).scale_to_m == UNIT_SCALE[units]


def test_unknown_units_are_refused():
    with pytest.raises(InputError, match="unknown units 'ft'"):
        _chain().with_units("ft")
    assert infer_units(1e6) == "mm" and infer_units(0.0) == "cm"
