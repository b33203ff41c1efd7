"""Networks, learning space, rotation and projection of the MoCaNet autoencoder."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scipy.spatial.transform import Rotation

from mocanet_anim import skeleton
from mocanet_anim.errors import ModelError
from mocanet_anim.model import Discriminator, MoCaNet, check_length, load_model, save_model, space
from mocanet_anim.model.net import count_parameters


@pytest.fixture(scope="module")
def model() -> MoCaNet:
    torch.manual_seed(0)
    m = MoCaNet()
    rng = np.random.default_rng(0)
    m.set_stats(
        torch.from_numpy(rng.normal(0, 0.2, (15, 3))).float(), torch.from_numpy(rng.uniform(0.1, 0.5, (15, 3))).float()
    )
    return m.eval()


def test_parameter_counts_match_the_official_architecture(model):
    assert abs(count_parameters(model) - 1.50e6) < 0.01e6
    assert abs(count_parameters(model.decoder) - 0.96e6) < 0.01e6
    assert abs(count_parameters(Discriminator(model.cfg)) - 0.16e6) < 0.01e6


@pytest.mark.parametrize("T", [64, 96, 120])
def test_shapes_through_every_module(model, T):
    B = 3
    x = torch.randn(B, 30, T)
    m, s, s_seq, v = model.encode(x)
    L = {64: 6, 96: 10, 120: 13}[T]  # official structure-sequence arithmetic
    assert m.shape == (B, 128, T // 8) and s.shape == (B, 256) and s_seq.shape == (B, 256, L) and v.shape == (B, 6, T)
    X = model.decode(m, s)
    assert X.shape == (B, 45, T)
    R = model.view_matrices(v)
    assert R.shape == (B, T, 3, 3)
    assert model.rotate(X, R).shape == (B, 45, T)
    assert model.project(X).shape == (B, 30, T)
    X_rec, x_rec = model.reconstruct(x)
    assert X_rec.shape == (B, 45, T) and x_rec.shape == (B, 30, T)
    assert model.cross(x, x.flip(0), x).shape == (B, 45, T)
    assert model.cross(x, x.flip(0), x, project=True).shape == (B, 30, T)
    model.update_s_cano(s.mean(0))
    for op in (model.view_canonical, model.structure_canonical, model.dual_canonical):
        assert op(x).shape == (B, 45, T)
    assert Discriminator(model.cfg)(x).shape == (B, T // 8)
    joints = model.output_to_joints(X)
    assert joints.shape == (B, T, 15, 3)
    assert model.joints_to_input(joints).shape == (B, 45, T)


def test_check_length():
    check_length(64)
    with pytest.raises(ModelError, match="multiple of 8"):
        check_length(60)


def test_decoder_equals_a_plain_convolution_of_the_concatenated_codes(model):
    m, s = torch.randn(2, 128, 8), torch.randn(2, 256)
    d = model.decoder
    full = torch.cat((m, s[:, :, None].expand(-1, -1, 8)), dim=1)
    ref = d.net(d.first(F.pad(F.interpolate(full, scale_factor=2), (3, 3), mode="reflect")))
    assert torch.allclose(d(m, s), ref, atol=1e-4)


def test_localize_globalize_round_trip():
    joints = torch.randn(2, 16, 15, 3, dtype=torch.float64)
    slots = space.localize(joints)
    assert torch.allclose(slots[:, 0, space.VELOCITY_SLOT], torch.zeros(2, 3, dtype=torch.float64))
    back = space.globalize(slots, start=joints[:, 0, skeleton.ROOT])
    assert torch.allclose(back, joints)


def _numpy_rotate_project(joints, R, mean, std):
    """Independent reference: rotate world joints per frame about the origin, keep x, y, localise, z-score."""
    T = joints.shape[1]
    out = np.einsum("btij,btkj->btki", R, joints)[..., :2]  # (B, T, 15, 2)
    root = out[:, :, 8]
    rel = np.delete(out, 8, axis=2) - root[:, :, None]
    vel = np.concatenate((np.zeros_like(root[:, :1]), np.diff(root, axis=1)), axis=1)
    slots = np.concatenate((rel, vel[:, :, None]), axis=2)
    slots = (slots - mean[:, :2]) / std[:, :2]
    return slots.reshape(slots.shape[0], T, 30).transpose(0, 2, 1)


def test_rotate_then_project_matches_numpy(model):
    rng = np.random.default_rng(3)
    B, T = 2, 16
    joints = rng.normal(0, 0.4, (B, T, 15, 3))
    joints -= joints[:, :1, 8:9]  # root starts at the origin, as the learning space restores it
    R = Rotation.random(B * T, random_state=4).as_matrix().reshape(B, T, 3, 3)
    mean, std = model.mean.double().numpy(), model.std.double().numpy()
    X = model.double().joints_to_input(torch.from_numpy(joints))
    got = model.project(model.rotate(X, torch.from_numpy(R))).numpy()
    model.float()
    assert np.allclose(got, _numpy_rotate_project(joints, R, mean, std), atol=1e-9)


def test_identity_view_projection_keeps_x_and_y(model):
    joints = torch.randn(1, 8, 15, 3)
    X = model.joints_to_input(joints)
    eye = torch.eye(3).expand(1, 8, 3, 3)
    assert torch.allclose(model.rotate(X, eye), X, atol=1e-5)
    assert torch.allclose(model.project(X), model.joints_to_input(joints[..., :2]), atol=1e-5)


def test_save_and_load_round_trip(tmp_path, model):
    model.update_s_cano(torch.randn(256))
    path = save_model(tmp_path / "m.safetensors", model, {"step": "7"})
    loaded = load_model(path)
    for (k, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), k
    x = torch.randn(2, 30, 64)
    assert torch.equal(loaded.cross(x, x, x), model.cross(x, x, x))


def test_loading_a_corrupt_or_foreign_file_is_a_model_error(tmp_path, model):
    path = save_model(tmp_path / "m.safetensors", model)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelError, match="corrupt"):
        load_model(path)
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "missing.safetensors")
    from safetensors.torch import save_file

    save_file({"a": torch.zeros(1)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(ModelError, match="not a mocanet-anim model"):
        load_model(tmp_path / "other.safetensors")


@pytest.mark.parametrize("T", [5, 64, 77, 130])
def test_retarget_whole_sequences_of_any_length(model, T):
    from mocanet_anim.model.infer import retarget

    rng = np.random.default_rng(T)
    src = rng.normal(0, 0.3, (T, 15, 2)).astype(np.float32)
    tgt = rng.normal(0, 0.3, (50, 15, 2)).astype(np.float32)
    out = retarget(model, src, tgt)
    assert out.shape == (T, 15, 3) and out.dtype == np.float32 and np.isfinite(out).all()
    assert np.allclose(out[0, skeleton.ROOT, :2], src[0, skeleton.ROOT], atol=1e-4)  # starts at the source's root
    if T % 8 == 0:  # no padding: the same as the batched cross-decoding
        xa = model.joints_to_input(torch.from_numpy(src)[None])
        xb = model.joints_to_input(torch.from_numpy(np.concatenate((tgt, tgt[-1:].repeat(6, 0))))[None])
        with torch.no_grad():
            ref = model.output_to_joints(model.cross(xa, xb, xa))[0].numpy()
        assert np.allclose(out - out[:, 8:9], ref - ref[:, 8:9], atol=1e-4)
    assert retarget(model, src, canonical_view=True, canonical_structure=True).shape == (T, 15, 3)


def test_retarget_rejects_bad_shapes(model):
    from mocanet_anim.errors import InputError
    from mocanet_anim.model.infer import retarget

    with pytest.raises(InputError, match="expected"):
        retarget(model, np.zeros((10, 15, 3)))
    with pytest.raises(InputError, match="too short"):
        retarget(model, np.zeros((1, 15, 2)))
