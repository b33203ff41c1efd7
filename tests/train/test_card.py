"""Packaging a run as the shipped model: the weights copied, the JSON card and its docs page."""

from __future__ import annotations

import hashlib
import json

import pytest

from _helpers import invoke
from mocanet_anim.errors import InputError
from mocanet_anim.model import load_model
from mocanet_anim.train.card import package


def test_a_run_is_packaged_with_a_card_that_reads_the_run(cli_runner, tiny_config, tmp_path):
    run = tmp_path / "run"
    invoke(cli_runner, ["train", "--config", tiny_config, "-o", run, "--set", "max_steps=6"])
    invoke(cli_runner, ["train", "--resume", run, "--set", "max_steps=12", "--set", "w_limb=2.0"])
    data, docs = tmp_path / "data", tmp_path / "card.md"
    data.mkdir()
    card = package(run, data, docs, first_command="mocanet-anim train --config tiny.toml -o runs/run")
    weights = data / "mocanet_default.safetensors"
    assert weights.read_bytes() == (run / "model.safetensors").read_bytes()
    assert card["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    load_model(weights)  # a loadable model
    saved = json.loads((data / "mocanet_default.json").read_text())
    assert saved["steps"] == 12 and saved["seed"] == 123
    assert saved["commands"][0] == "mocanet-anim train --config tiny.toml -o runs/run"
    assert "--set w_limb=2.0 --set max_steps=12  # from step 6" in saved["commands"][1]  # config_history.txt
    vals = saved["validation"]
    assert vals["untrained"]["step"] == 0 and vals["final"]["step"] == 12
    assert vals["final"]["mpjpe"] > 0 and -1 <= vals["final"]["depth_corr"] <= 1
    text = docs.read_text()
    assert "CC BY-NC 4.0" in text and "NON-COMMERCIAL" in text and card["sha256"] in text


def test_a_folder_that_is_not_a_run_is_refused(tmp_path):
    with pytest.raises(InputError, match="not a finished training run folder"):
        package(tmp_path, tmp_path, None)
    assert list(tmp_path.iterdir()) == []


def test_only_the_model_of_a_validation_step_can_ship(cli_runner, tiny_config, tmp_path):
    from mocanet_anim.model.net import save_model

    run = tmp_path / "run"
    invoke(cli_runner, ["train", "--config", tiny_config, "-o", run])  # validates at 0, 6, 12
    other = tmp_path / "step7.safetensors"
    save_model(other, load_model(run / "model.safetensors"), {"step": "7"})
    data = tmp_path / "data"
    data.mkdir()
    with pytest.raises(InputError, match="no validation at step 7"):
        package(run, data, None, weights=other)
    assert list(data.iterdir()) == []
    save_model(other, load_model(run / "model.safetensors"), {"step": "6"})
    assert package(run, data, None, weights=other)["validation"]["final"]["step"] == 6
