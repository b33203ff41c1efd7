"""``mocanet-anim train``: a tiny run end to end, resume, bad inputs, NaN, data parallel."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from _helpers import assert_clean_error, invoke
from mocanet_anim.model import load_model
from mocanet_anim.train.checkpoint import latest_step


def _rows(run: Path, kind: str = "train") -> list[dict[str, str]]:
    with open(run / "log.csv", newline="") as fh:
        return [r for r in csv.DictReader(fh) if r["kind"] == kind]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_tiny_run_writes_every_artefact(cli_runner, tiny_config, tmp_path):
    run = tmp_path / "run"
    result = invoke(cli_runner, ["train", "--config", tiny_config, "-o", run])
    assert "trained to step 12" in result.stdout and "validation retarget MPJPE" in result.stdout
    for name in ("config.toml", "split.json", "log.csv", "loss_curve.png", "model.safetensors"):
        assert (run / name).is_file(), name
    assert (run / "loss_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert latest_step(run) == 12
    assert len(list((run / "checkpoints").glob("*.safetensors"))) == 2  # keep_checkpoints
    train_rows, val_rows = _rows(run), _rows(run, "val")
    assert [int(r["step"]) for r in train_rows] == list(range(2, 13, 2))
    assert [int(r["step"]) for r in val_rows] == [0, 6, 12]  # step 0 = the untrained model
    assert all(float(r["mpjpe"]) > 0 and float(r["copy_mpjpe"]) > 0 for r in val_rows)
    assert float(train_rows[-1]["loss_g"]) < float(train_rows[0]["loss_g"])
    model = load_model(run / "model.safetensors")
    assert int(model.s_cano_count) == 12
    # a second run into the same folder is refused (nothing overwritten)
    before = _snapshot(run)
    assert_clean_error(
        invoke(cli_runner, ["train", "--config", tiny_config, "-o", run], exit_code=1), "already exists", "--resume"
    )
    assert _snapshot(run) == before


def test_resume_with_changed_settings_keeps_them_for_the_next_resume(cli_runner, tiny_config, tmp_path):
    run = tmp_path / "run"
    invoke(cli_runner, ["train", "--config", tiny_config, "-o", run, "--set", "max_steps=4"])
    result = invoke(cli_runner, ["train", "--resume", run, "--set", "max_steps=6", "--set", "w_hand=1.5"])
    assert "config changed from step 4 on" in result.stderr
    text = (run / "config.toml").read_text()
    assert "max_steps = 6" in text and "w_hand = 1.5" in text
    assert (
        run / "config_history.txt"
    ).read_text() == "step 4: resumed with w_hand=1.5 max_steps=6 (was w_hand=0.0 max_steps=4)\n"
    assert _rows(run)[-1]["hand"] != ""  # the prior is on from then on
    invoke(cli_runner, ["train", "--resume", run])  # already at max_steps: nothing changes
    assert (run / "config_history.txt").read_text().count("\n") == 1


def test_ablation_flags_reach_the_config(cli_runner, tiny_config, tmp_path):
    run = tmp_path / "abl"
    invoke(
        cli_runner,
        ["train", "--config", tiny_config, "-o", run, "--no-adv", "--no-vc", "--no-sc", "--set", "max_steps=2"],
    )
    text = (run / "config.toml").read_text()
    assert "use_adv = false" in text and "use_vc = false" in text and "use_sc = false" in text
    row = _rows(run)[-1]
    assert row["adv"] == "" and row["vc_X"] == "" and row["sc_X"] == "" and row["rec"] != ""


@pytest.mark.parametrize(
    ("text", "sets", "fragments"),
    [
        ("max_stepz = 3\n", [], ["unknown config key 'max_stepz'"]),
        ("max_steps = 'ten'\n", [], ["'max_steps' must be an integer"]),
        ("", ["lr=fast"], ["'lr' must be a number"]),
        ("", ["model.decoder_dropot=0.1"], ["unknown config key 'model.decoder_dropot'"]),
        ("", ["use_adv=1"], ["'use_adv' must be true or false"]),
        ("seq_len = 60\n", [], ["multiple of 8"]),
        ("max_steps = [\n", [], ["not valid TOML"]),
    ],
)
def test_bad_configs_are_one_line_errors(cli_runner, tmp_path, text, sets, fragments):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    args = ["train", "--config", cfg, "-o", tmp_path / "run"]
    for s in sets:
        args += ["--set", s]
    assert_clean_error(invoke(cli_runner, args, exit_code=1), *fragments)
    assert not (tmp_path / "run").exists()


def test_an_empty_data_folder_is_a_clean_error(cli_runner, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'data = ["{empty.as_posix()}"]\n')
    assert_clean_error(
        invoke(cli_runner, ["train", "--config", cfg, "-o", tmp_path / "run"], exit_code=1), "no .bvh files"
    )
    assert not (tmp_path / "run").exists()


def test_unmappable_bvh_files_are_skipped_with_a_warning_naming_them(
    cli_runner, tmp_path, synth_mocap, tiny_config, bvh_writer, odd_names, unmappable_bvh
):
    data = tmp_path / "data"
    shutil.copytree(synth_mocap, data)
    bvh_writer(data / "synth" / "subject0" / "odd.bvh", 110, seed=5, names=odd_names)  # mapped by its shape
    unmappable_bvh(data / "synth" / "subject0" / "robot.bvh")
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        tiny_config.read_text()
        .replace(synth_mocap.as_posix(), data.as_posix())
        .replace("max_steps = 12", "max_steps = 2")
    )
    result = invoke(cli_runner, ["train", "--config", cfg, "-o", tmp_path / "run"])
    assert "robot.bvh" in result.stderr and "skipped" in result.stderr
    assert "odd.bvh" not in result.stderr
    # only unmappable files: an error
    only_bad = tmp_path / "bad"
    only_bad.mkdir()
    unmappable_bvh(only_bad / "robot.bvh")
    cfg.write_text(f'data = ["{only_bad.as_posix()}"]\n')
    result = invoke(cli_runner, ["train", "--config", cfg, "-o", tmp_path / "run2"], exit_code=1)
    assert "none of the 1 BVH files" in result.stderr.strip().splitlines()[-1]
    assert "unmappable" in result.stderr


def test_a_corrupt_checkpoint_on_resume_is_a_clean_error_and_nothing_changes(cli_runner, tiny_config, tmp_path):
    run = tmp_path / "run"
    invoke(cli_runner, ["train", "--config", tiny_config, "-o", run, "--set", "max_steps=4"])
    weights = run / "checkpoints" / "step_00000004.safetensors"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0xFF  # flip one byte of the weights
    weights.write_bytes(bytes(data))
    before = _snapshot(run)
    result = invoke(cli_runner, ["train", "--resume", run, "--set", "max_steps=8"], exit_code=1)
    assert_clean_error(result, "corrupt", "nothing was changed")
    assert _snapshot(run) == before
    (run / "checkpoints" / "latest.json").write_text("{")
    assert_clean_error(invoke(cli_runner, ["train", "--resume", run], exit_code=1), "corrupt")
    assert_clean_error(
        invoke(cli_runner, ["train", "--resume", tmp_path / "nowhere"], exit_code=1), "not a training run folder"
    )


def test_a_nan_loss_stops_training_and_keeps_the_last_good_checkpoint(cli_runner, tiny_config, tmp_path):
    run = tmp_path / "run"
    invoke(cli_runner, ["train", "--config", tiny_config, "-o", run, "--set", "max_steps=4"])
    good = _snapshot(run / "checkpoints")
    model_before = (run / "model.safetensors").read_bytes()
    # a huge learning rate blows the weights up within a few steps
    result = invoke(
        cli_runner,
        [
            "train",
            "--resume",
            run,
            "--set",
            "max_steps=40",
            "--set",
            "lr=1e30",
            "--set",
            "ckpt_every=100",
            "--set",
            "val_every=100",
        ],
        exit_code=1,
    )
    last = result.stderr.strip().splitlines()[-1]  # after the progress lines
    assert last.startswith("Error: ") and "NaN or infinite" in last and "last good checkpoint (step 4) is kept" in last
    assert "Traceback" not in result.stderr
    assert _snapshot(run / "checkpoints") == good
    assert (run / "model.safetensors").read_bytes() == model_before


def _train_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "mocanet_anim.cli", "train", *args]


def test_kill_9_then_resume_repeats_the_uninterrupted_losses(tiny_config, tmp_path):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    ref, run = tmp_path / "ref", tmp_path / "run"
    sets = ["--set", "max_steps=20", "--set", "val_every=1000"]
    subprocess.run(
        _train_cmd("--config", str(tiny_config), "-o", str(ref), *sets),
        check=True,
        env=env,
        capture_output=True,
        timeout=300,
    )
    # the same run, killed with SIGKILL once a checkpoint past step 4 exists
    proc = subprocess.Popen(
        _train_cmd(
            "--config", str(tiny_config), "-o", str(run), "--set", "max_steps=100000", "--set", "val_every=1000"
        ),
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 240
        while (latest_step(run) or 0) < 8 and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    killed_at = latest_step(run)
    assert killed_at is not None and 8 <= killed_at < 20
    subprocess.run(_train_cmd("--resume", str(run), *sets), check=True, env=env, capture_output=True, timeout=300)
    cols = ("step", "lr", "loss_g", "loss_d", "rec", "adv", "vc_X", "sc_X", "trip")
    got = [[r[c] for c in cols] for r in _rows(run)]
    want = [[r[c] for c in cols] for r in _rows(ref)]
    assert got == want  # every logged step, before and after the kill


@pytest.mark.skipif(shutil.which("torchrun", path=str(Path(sys.executable).parent)) is None, reason="torchrun missing")
def test_torchrun_data_parallel_with_two_cpu_processes(tiny_config, tmp_path):
    torchrun = shutil.which("torchrun", path=str(Path(sys.executable).parent))
    run = tmp_path / "ddp"
    # gloo on the loopback interface: the processes talk to each other on this machine only
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1", GLOO_SOCKET_IFNAME="lo")
    result = subprocess.run(
        [
            torchrun,
            "--standalone",
            "--nproc_per_node",
            "2",
            "-m",
            "mocanet_anim.cli",
            "train",
            "--config",
            str(tiny_config),
            "-o",
            str(run),
            "--set",
            "max_steps=4",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "data-parallel: 2 processes, weights identical" in result.stderr
    assert latest_step(run) == 4
    assert len(_rows(run)) == 2  # only rank 0 logs


def test_a_run_folder_in_use_by_a_live_process_is_refused(cli_runner, tiny_config, tmp_path):
    run = tmp_path / "run"
    invoke(cli_runner, ["train", "--config", tiny_config, "-o", run, "--set", "max_steps=2"])
    assert not (run / "train.lock").exists()  # released at the end
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (run / "train.lock").write_text(f"{other.pid}\n")
        result = invoke(cli_runner, ["train", "--resume", run, "--set", "max_steps=4"], exit_code=1)
        assert f"in use by training process {other.pid}" in result.stderr
    finally:
        other.kill()
        other.wait()
    invoke(cli_runner, ["train", "--resume", run, "--set", "max_steps=4"])  # a stale lock is taken over
    assert latest_step(run) == 4
