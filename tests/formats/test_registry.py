"""formats.registry: extensions derived from the registered formats, and the interchange .npz as a format."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import formats
from mocanet_anim.errors import FormatError
from mocanet_anim.formats import registry
from mocanet_anim.skeleton import JOINT_NAMES
from mocanet_anim.types import Animation, Joints3D


def test_extension_lists_derive_from_the_formats():
    animation = (".bvh", ".gltf", ".glb", ".usda", ".usdc", ".usdz", ".fbx")
    assert registry.extensions(kind="animation", writable=True) == animation
    assert registry.extensions(writable=True) == (*animation, ".npz")
    assert registry.extensions(readable=True) == (
        ".bvh",
        ".gltf",
        ".glb",
        ".usda",
        ".usdc",
        ".usdz",
        ".usd",
        ".fbx",
        ".npz",
    )
    assert registry.extensions(kind="interchange") == (".npz",)
    assert ".usd" not in registry.extensions(writable=True)  # read, never written
    assert formats.SUPPORTED_EXTENSIONS == registry.extensions(kind="animation", writable=True)
    assert formats.READABLE_EXTENSIONS == registry.extensions(readable=True)
    assert set(registry.extensions()) == {e for spec in registry.FORMATS for e in spec.extensions}
    with pytest.raises(ValueError, match="unknown format kind"):
        registry.extensions(kind="video")


def test_every_writable_extension_picks_its_format():
    for ext in registry.extensions(writable=True):
        assert ext in registry.format_for("x" + ext).writes
    with pytest.raises(FormatError, match=r"\('\.usd'\)"):
        registry.format_for("x.usd")  # readable only
    assert registry.format_for("x.usd", for_writing=False).name == "USD"
    with pytest.raises(FormatError) as err:
        registry.format_for("x.abc")
    assert all(e in str(err.value) for e in registry.extensions(writable=True))


def test_npz_is_a_format_with_the_data_types_own_bytes(tmp_path, anim):
    spec = registry.format_for("a.npz")
    assert spec.kind == "interchange" and spec.name == "animation .npz" and spec.options == ()
    assert formats.write(anim, tmp_path / "a.npz") == [tmp_path / "a.npz"]
    anim.save(tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    back = formats.read(tmp_path / "a.npz")
    np.testing.assert_array_equal(back.rotations, anim.rotations)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.npz"]  # no temporary left
    assert formats.inspect(tmp_path / "a.npz")["format"] == "animation .npz"


def test_npz_holds_3d_joints_too_and_only_it_does(tmp_path):
    joints = Joints3D(np.random.default_rng(0).normal(size=(5, len(JOINT_NAMES), 3)).astype(np.float32), 30.0)
    formats.write(joints, tmp_path / "j.npz")
    joints.save(tmp_path / "k.npz")
    assert (tmp_path / "j.npz").read_bytes() == (tmp_path / "k.npz").read_bytes()
    assert Joints3D.load(tmp_path / "j.npz").num_frames == 5
    for ext in registry.extensions(kind="animation", writable=True):
        with pytest.raises(FormatError, match="cannot hold Joints3D"):
            formats.write(joints, tmp_path / ("j" + ext))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["j.npz", "k.npz"]


def test_npz_takes_no_units_or_axis(tmp_path, anim):
    with pytest.raises(FormatError, match=r"animation \.npz is always in metres"):
        formats.write(anim, tmp_path / "a.npz", units="cm")
    with pytest.raises(FormatError, match=r"always \+Y up"):
        formats.write(anim, tmp_path / "a.npz", up_axis="Z")
    assert formats.write(anim, tmp_path / "a.npz", units="m", mesh=False) == [tmp_path / "a.npz"]


def test_invalid_data_is_refused_before_anything_is_written(tmp_path, anim):
    bad = Animation(
        anim.joint_names,
        anim.parents,
        anim.rest_translations,
        anim.rest_rotations,
        anim.rotations * np.nan,
        anim.root_translation,
        anim.fps,
    )
    with pytest.raises(Exception, match="a.npz"):
        formats.write(bad, tmp_path / "a.npz")
    assert not list(tmp_path.iterdir())
