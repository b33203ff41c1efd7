"""Training config: TOML, overrides, type checks, round trip."""

from __future__ import annotations

import pytest

from mocanet_anim.errors import ConfigError
from mocanet_anim.train.config import TrainConfig, config_to_toml, load_config


def test_defaults_follow_the_paper():
    cfg = TrainConfig()
    assert (cfg.batch_size, cfg.lr, cfg.betas, cfg.seed, cfg.K, cfg.seq_len, cfg.fps) == (
        64,
        1e-4,
        [0.5, 0.999],
        123,
        3,
        64,
        30.0,
    )
    assert (cfg.w_rec, cfg.w_adv, cfg.w_trip, cfg.w_vc_X, cfg.w_sc_X, cfg.w_vc_m) == (15.0, 2.0, 10.0, 5.0, 5.0, 2.0)
    assert cfg.limb_scale == [0.5, 2.0]


def test_toml_and_overrides(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('max_steps = 50\nlr = 1\ndata = ["a", "b"]\n[model]\ndecoder_dropout = 0.1\n')
    cfg = load_config(path, ["batch_size=8", "model.s_cano_decay=0.5", "split=builtin", "betas=[0.9, 0.99]"])
    assert cfg.max_steps == 50 and cfg.lr == 1.0 and isinstance(cfg.lr, float)
    assert cfg.data == ["a", "b"] and cfg.batch_size == 8 and cfg.split == "builtin"
    assert cfg.model.decoder_dropout == 0.1 and cfg.model.s_cano_decay == 0.5 and cfg.betas == [0.9, 0.99]


def test_written_config_reads_back_identically(tmp_path):
    cfg = load_config(None, ["max_steps=7", "use_sc=false", 'data=["x y", "z\\"q"]', "model.decoder_dropout=0.3"])
    path = tmp_path / "out.toml"
    path.write_text(config_to_toml(cfg))
    assert load_config(path) == cfg


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        (["nope=1"], "unknown config key 'nope'"),
        (["batch_size=2.5"], "'batch_size' must be an integer"),
        (["data=3"], "'data' must be a list"),
        (["data=[1]"], "'data[0]' must be a string"),
        (["model=3"], "'model' must be a table"),
        (["max_steps"], "expected key=value"),
        (["val_fraction=0.6", "test_fraction=0.5"], "val_fraction + test_fraction"),
        (["limb_scale=[2, 1]"], "limb_scale"),
        (['sample_by="take"'], "sample_by must be 'window' or 'clip'"),
    ],
)
def test_bad_values_are_config_errors(overrides, fragment):
    with pytest.raises(ConfigError, match=None) as info:
        load_config(None, overrides)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.toml")


def test_the_shipped_default_config_loads():
    from pathlib import Path

    cfg = load_config(Path(__file__).resolve().parents[2] / "configs" / "default.toml")
    assert cfg.num_threads == 1 and cfg.max_steps == 30000 and cfg.ckpt_every <= 500


def test_the_smoke_config_loads():
    from pathlib import Path

    cfg = load_config(Path(__file__).resolve().parents[2] / "configs" / "smoke.toml")
    assert cfg.max_steps == 100 and cfg.batch_size == 8
