"""``mocanet-anim evaluate`` end to end on a tiny model and a few real test clips, and its errors."""

from __future__ import annotations

import re

import pytest
from _helpers import assert_clean_error, invoke, make_test_model, no_new_files

from mocanet_anim.cli import cli
from mocanet_anim.model import save_model


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "tiny.safetensors"
    save_model(path, make_test_model(), extra={"note": "test fixture: random initialisation"})
    return path


def overall(text: str, method: str) -> tuple[float, float]:
    m = re.search(rf"^\| {re.escape(method)} \| [\d.]+ \| [\d.]+ \| ([\d.]+) \| ([\d.]+) \|$", text, re.M)
    assert m, text
    return float(m.group(1)), float(m.group(2))


def test_evaluate_end_to_end(cli_runner, shared_data, tiny_model, tmp_path):
    out = tmp_path / "RESULTS.md"
    args = ["evaluate", "--suite", "retarget", "--model", tiny_model, "--data", shared_data / "mocap",
            "--max-clips", "3", "--variants", "1", "-o", out]  # fmt: skip
    res = invoke(cli_runner, args)
    assert "wrote" in res.stdout
    text = out.read_text()
    assert "| **OVERALL** |" in text and "sha256" in text and "--max-clips 3" in text
    mse_gt, mpjpe_gt = overall(text, "3DGT+IK")
    mse, mpjpe = overall(text, "Ours")
    assert mse_gt == 0.0 and mpjpe_gt == 0.0
    assert mpjpe > 0.0 and mse > 0.0  # an untrained model is far from the ground truth
    first = text
    invoke(cli_runner, args)
    assert out.read_text() == first  # a second run gives the same numbers


def test_evaluate_all_with_model_adds_clustering(cli_runner, shared_data, tiny_model, tmp_path):
    out = tmp_path / "RESULTS.md"
    res = invoke(cli_runner, ["evaluate", "--suite", "all", "--model", tiny_model, "--data", shared_data / "mocap",
                              "--max-clips", "4", "--variants", "0", "-o", out])  # fmt: skip
    assert "clustering dual-canonical: ARI" in res.stdout
    text = out.read_text()
    assert "## Motion clustering" in text and "| Canonical (ours) | 0.347 | 0.707 |" in text
    rows = re.findall(r"^\| (dual-canonical|motion code) \| ([-\d.]+) \| ([-\d.]+) \| ([-\d.]+) \| ([-\d.]+) \| ([-\d.]+) \|$", text, re.M)
    assert [r[0] for r in rows] == ["dual-canonical", "motion code"]
    for r in rows:
        assert all(-1.0 <= float(v) <= 1.0 for v in r[1:])
    assert "## Motion retrieval" in text
    p1 = re.findall(r"^\| (?:dual-canonical|motion code) \| ([\d.]+) \| ([\d.]+) \|$", text, re.M)
    assert len(p1) == 2 and all(0.0 <= float(v) <= 1.0 for row in p1 for v in row)


def test_evaluate_without_model_gives_the_lower_bound(cli_runner, shared_data, tmp_path):
    out = tmp_path / "r.md"
    invoke(cli_runner, ["evaluate", "--data", shared_data / "mocap", "--max-clips", "2", "--variants", "1", "-o", out])
    text = out.read_text()
    assert "| Ours | 0.891 | 1.261 | not run | not run |" in text
    assert "Not run: they need a model" in text


@pytest.mark.parametrize(
    "extra, fragment",
    [
        (["--suite", "bogus"], "unknown suite"),
        (["--suite", "retrieval"], "needs a model"),
        (["--suite", "clustering"], "needs a model"),
        (["--model", "/nonexistent/m.safetensors"], "not found"),
        (["--data", "/nonexistent/mocap"], "not found"),
    ],
)
def test_bad_input_is_one_line(cli_runner, tmp_path, extra, fragment):
    before = {p.name for p in tmp_path.iterdir()}
    res = cli_runner.invoke(cli, ["evaluate", *extra, "-o", str(tmp_path / "r.md")])
    assert res.exit_code == 1
    assert_clean_error(res, fragment)
    no_new_files(tmp_path, before)
