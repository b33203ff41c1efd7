"""The ablation rows: the training script's plumbing (tiny runs) and ``evaluate --ablations``."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from _helpers import assert_clean_error, invoke, make_test_model
from mocanet_anim.cli import cli
from mocanet_anim.model import save_model
from mocanet_anim.train import data as tdata
from mocanet_anim.train.config import config_to_toml, load_config

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "train_ablations.sh"
VARIANTS = {"full": {}, "no_adv": {"use_adv": False}, "no_vc": {"use_vc": False}, "no_sc": {"use_sc": False}}


def fake_run(folder: Path, steps: int = 5, seed: int = 0, **switches) -> Path:
    """A run folder as ``mocanet-anim train`` leaves it: config.toml and a (random) model."""
    folder.mkdir(parents=True)
    cfg = load_config(ROOT / "configs" / "smoke.toml", [f"max_steps={steps}"])
    for k, v in switches.items():
        setattr(cfg, k, v)
    (folder / "config.toml").write_text(config_to_toml(cfg))
    save_model(folder / "model.safetensors", make_test_model(seed), extra={"step": str(steps)})
    return folder


def test_evaluate_adds_one_row_per_ablation(cli_runner, shared_data, tmp_path):
    runs = [fake_run(tmp_path / f"abl_{n}", seed=i, **sw) for i, (n, sw) in enumerate(VARIANTS.items())]
    out = tmp_path / "R.md"
    res = invoke(
        cli_runner,
        [
            "evaluate",
            "--suite",
            "retarget",
            "--model",
            "none",
            "--data",
            shared_data / "mocap",
            "--max-clips",
            "2",
            "--variants",
            "1",
            "--ablations",
            ",".join(map(str, runs)),
            "-o",
            out,
        ],
    )
    text = out.read_text()
    for row in ("Full model (5 steps)", "w/o adv (5 steps)", "w/o VC (5 steps)", "w/o SC (5 steps)"):
        assert re.search(rf"^\| {re.escape(row)} \|", text, re.M), text
        assert f"retarget {row}: MSE" in res.stdout
    assert "## Ablations (paper Table 3 protocol)" in text and "same budget: 5 steps" in text
    assert "| paper: MPJPE x 10^-1 | 1.785 | 1.602 | 1.693 | 1.261 |" in text
    assert text.count("sha256") == 4 and "benchmarks/train_ablations.sh 5" in text


def test_ablations_must_share_a_budget(cli_runner, shared_data, tmp_path):
    a = fake_run(tmp_path / "a", steps=5)
    b = fake_run(tmp_path / "b", steps=7, use_adv=False)
    res = cli_runner.invoke(
        cli, ["evaluate", "--data", str(shared_data / "mocap"), "--ablations", f"{a},{b}", "-o", str(tmp_path / "r.md")]
    )
    assert res.exit_code == 1
    assert_clean_error(res, "different budgets")
    assert not (tmp_path / "r.md").exists()


def test_training_script_plumbing(shared_data, tmp_path):
    """Four 2-step runs on a few copied clips, with the smoke config, then their rows."""
    split = tdata.read_split(tdata.BUILTIN_SPLIT)["files"]
    picks = [f for f in sorted(split["train"]) if f.startswith("bandai")][:2] + [
        f for f in sorted(split["val"]) if f.startswith("bandai")
    ][:1]
    for rel in picks:
        (tmp_path / "mocap" / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(shared_data / "mocap" / rel, tmp_path / "mocap" / rel)
    env = dict(os.environ, MOCANET_ANIM=f"{sys.executable} -m mocanet_anim.cli", OMP_NUM_THREADS="1")
    cmd = [
        str(SCRIPT),
        "2",
        str(ROOT / "configs" / "smoke.toml"),
        str(tmp_path / "runs" / "abl"),
        "--set",
        f'data=["{tmp_path / "mocap"}"]',
        "--set",
        "progress=false",
        "--set",
        "val_pairs=4",
        "--set",
        "stats_windows=64",
    ]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    runs = [tmp_path / "runs" / f"abl_{n}" for n in VARIANTS]
    for r, sw in zip(runs, VARIANTS.values()):
        cfg = load_config(r / "config.toml")
        assert (r / "model.safetensors").is_file() and cfg.max_steps == 2 and cfg.seed == 123 and cfg.split == "builtin"
        assert (cfg.use_adv, cfg.use_vc, cfg.use_sc) == (
            sw.get("use_adv", True),
            sw.get("use_vc", True),
            sw.get("use_sc", True),
        )
    assert done.stdout.strip().splitlines()[-1].endswith(f"--ablations {','.join(map(str, runs))} -o docs/RESULTS.md")
    again = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and again.stdout.count(", kept") == 4  # finished runs are kept
    bad = subprocess.run([str(SCRIPT), "zero"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "STEPS must be a positive whole number" in bad.stderr
