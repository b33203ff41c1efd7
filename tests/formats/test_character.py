"""formats.character: character file extensions from the registry, ``--embed`` through the one commit."""

from __future__ import annotations

import json

import pytest

from mocanet_anim import formats
from mocanet_anim.errors import FormatError, RigError
from mocanet_anim.formats import _commit, character, registry


def test_character_extensions_are_the_registrys_skeleton_formats():
    assert character.CHARACTER_EXTENSIONS == registry.extensions(kind="animation", readable=True)
    assert ".npz" not in character.CHARACTER_EXTENSIONS
    with pytest.raises(FormatError, match="not a character file"):
        character.read_character_skeleton("walk.npz")


@pytest.mark.parametrize("ext", [".glb", ".gltf"])
def test_embed_adds_one_animation_and_keeps_the_rest(tmp_path, anim, ext):
    src = tmp_path / f"char{ext}"
    formats.write(anim, src)
    out = tmp_path / f"copy{ext}"
    assert character.embed_animation(src, anim, out, name="walk") == out
    doc, _ = character._glb_chunks(out.read_bytes(), str(out)) if ext == ".glb" else (json.loads(out.read_text()), b"")
    assert [a["name"] for a in doc["animations"]] == [anim.meta.get("name") or "Take", "walk"]
    back = formats.read(out)
    assert back.joint_names == anim.joint_names


def test_embed_writes_through_the_commit(tmp_path, anim, monkeypatch):
    src = tmp_path / "char.glb"
    formats.write(anim, src)
    seen = []
    real = _commit.commit
    monkeypatch.setattr(_commit, "commit", lambda files: seen.append(list(files)) or real(files))
    character.embed_animation(src, anim, tmp_path / "copy.glb")
    assert seen == [[tmp_path / "copy.glb"]]

    def full(files):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(_commit, "commit", full)
    with pytest.raises(FormatError, match="nothing was written"):
        character.embed_animation(src, anim, tmp_path / "again.glb")
    assert not (tmp_path / "again.glb").exists()


def test_embed_refuses_another_kind_or_other_joints(tmp_path, anim, make_anim):
    src = tmp_path / "char.glb"
    formats.write(anim, src)
    with pytest.raises(FormatError, match="keeps the character's format"):
        character.embed_animation(src, anim, tmp_path / "copy.gltf")
    with pytest.raises(FormatError, match="animation layer"):
        character.embed_usd_layer(tmp_path / "char.usda", anim, tmp_path / "layer.usdz")
    other = make_anim()
    renamed = type(other)(
        tuple("x" + n for n in other.joint_names),
        other.parents,
        other.rest_translations,
        other.rest_rotations,
        other.rotations,
        other.root_translation,
        other.fps,
    )
    with pytest.raises(RigError, match="not a joint of the character's skin"):
        character.embed_animation(src, renamed, tmp_path / "copy.glb")
