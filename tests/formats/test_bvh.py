"""formats.bvh: the one import for BVH, re-exporting the data, reader and writer modules."""

from __future__ import annotations

from mocanet_anim.formats import bvh, bvh_data, bvh_read, bvh_write


def test_public_names_are_the_split_modules_own():
    assert bvh.BvhData is bvh_data.BvhData
    assert bvh.read_bvh is bvh_read.read_bvh and bvh.bvh_to_animation is bvh_read.bvh_to_animation
    assert bvh.write_bvh is bvh_write.write_bvh and bvh.rebase_rest is bvh_write.rebase_rest
    for name in bvh.__all__:
        assert getattr(bvh, name) is not None, name


def test_write_then_read_through_the_facade(tmp_path, anim, same_animation):
    out = tmp_path / "a.bvh"
    out.write_text(bvh.write_bvh(anim, units="m"))
    back = bvh.read_bvh_animation(out)
    assert back.meta["units"] == "m"
    same_animation(bvh.rebase_rest(back, anim), anim)
