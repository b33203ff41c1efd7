"""Batch export (``mocanet_anim.batch``): manifest, resume, lock, local pool, and a real Ray cluster on loopback.

The Ray tests start a head and one more node (``ray start``, 1 CPU each) on loopback for this module
and stop them at the end (``ray stop --force``); without Ray they skip, or fail under
``MOCANET_REQUIRE_SHARED=1``.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import missing

from _helpers import assert_clean_error, invoke, make_test_model
from mocanet_anim import render
from mocanet_anim.batch import LOCK, MANIFEST, read_manifest
from mocanet_anim.model import save_model
from mocanet_anim.types import PoseTrack2D

SIZE, FPS = 256, 30.0
# (name, motion, frames, turn): a short first clip, so a driver killed after the first output has work left
CLIPS = [
    ("a_walk", "walk", 120, 0.0),
    ("b_squat", "squat", 600, 0.0),
    ("d_wave", "wave", 600, 90.0),
    ("e_walk", "walk", 600, 45.0),
    ("f_squat", "squat", 600, -60.0),
]
BROKEN = "c_broken.npz"
GOOD = [c[0] for c in CLIPS]

# A loopback address Ray keeps as it is: it rewrites "127.0.0.1" and "localhost" to the machine's own
# network address (for clusters of several machines); the tests' traffic stays on the loopback range.
LOOPBACK = "127.0.0.2"


def _runner() -> CliRunner:
    try:
        return CliRunner(mix_stderr=False)
    except TypeError:  # click >= 8.2
        return CliRunner()


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("batch_model") / "tiny.safetensors"
    save_model(path, make_test_model(), extra={"note": "test fixture: random initialisation"})
    return path


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> Path:
    """Six pose tracks, one of them corrupt (a truncated .npz)."""
    folder = tmp_path_factory.mktemp("batch_clips")
    for name, kind, n, turn in CLIPS:
        motion = render.synthetic_motion(kind, n, FPS, turn=turn)
        cam = render.fit_camera(motion.joints, SIZE, SIZE, yaw=-30.0, pitch=5.0)
        PoseTrack2D(render.project(motion, cam), np.ones((n, 15)), FPS, (SIZE, SIZE)).save(folder / f"{name}.npz")
    (folder / BROKEN).write_bytes((folder / "a_walk.npz").read_bytes()[:300])
    return folder


@pytest.fixture(scope="module")
def refs(clips, tiny_model, tmp_path_factory) -> dict[str, bytes]:
    """Each good clip exported alone, in this process (the bytes every batch must reproduce)."""
    folder = tmp_path_factory.mktemp("batch_refs")
    out = {}
    for name in GOOD:
        invoke(
            _runner(),
            ["export", clips / f"{name}.npz", "--rig", "mixamo", "-o", folder / f"{name}.bvh", "--model", tiny_model],
        )
        out[name] = (folder / f"{name}.bvh").read_bytes()
    return out


def _export(clips: Path, out: Path, model: Path, *extra: str, env: dict | None = None, popen: bool = False):
    cmd = [
        sys.executable,
        "-m",
        "mocanet_anim.cli",
        "export",
        str(clips),
        "--rig",
        "mixamo",
        "-o",
        str(out),
        "--model",
        str(model),
        "--format",
        "bvh",
        *extra,
    ]
    env = dict(env or os.environ, PYTHONWARNINGS="ignore")
    if popen:
        return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)


def _outputs(out: Path) -> dict[str, bytes]:
    return {p.stem: p.read_bytes() for p in sorted(out.glob("*.bvh"))}


def _runs(out: Path) -> list[list[dict]]:
    """The manifest's input records, one list per batch run."""
    runs: list[list[dict]] = []
    for rec in read_manifest(out / MANIFEST):
        if rec["kind"] == "batch":
            runs.append([])
        else:
            runs[-1].append(rec)
    return runs


def _status(run: list[dict]) -> dict[str, str]:
    return {Path(r["input"]).stem: r["status"] for r in run}


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


def _check_one_bad(res, out: Path, refs: dict[str, bytes]) -> None:
    """5 outputs byte-identical to single exports, the corrupt clip's one-line error, exit 1, a complete manifest."""
    assert res.returncode == 1, res.stderr[-3000:]
    assert "Traceback" not in res.stderr + res.stdout
    assert _outputs(out) == refs
    err = _lines(res.stderr)
    errors = [ln for ln in err if ln.startswith("Error:")]
    assert len(errors) == 1 and BROKEN in errors[0], err
    assert err[-1] == f"5 of 6 inputs exported; 1 failed: {BROKEN}"
    assert len([ln for ln in _lines(res.stdout) if ln.startswith("Wrote ")]) == 5
    run = _runs(out)[-1]
    assert _status(run) == {**dict.fromkeys(GOOD, "done"), BROKEN[:-4]: "failed"}
    bad = next(r for r in run if r["status"] == "failed")
    assert errors[0] == f"Error: {bad['error']}" and "\n" not in bad["error"]
    for r in run:
        assert len(r["input_sha256"]) == 64 and len(r["options_sha256"]) == 64 and r["seconds"] is not None
        if r["status"] == "done":
            assert r["quality"]["frames"] > 0 and 0 <= r["quality"]["detection_coverage"] <= 1
            assert set(r["files_sha256"]) == {Path(r["output"]).name}
    assert not (out / LOCK).exists()


# --------------------------------------------------------------------------------------------
# local: manifest, resume, retry, force, lock


def test_rerun_skips_done_retry_failed_and_force(tmp_path, clips, tiny_model, refs):
    folder = tmp_path / "in"
    folder.mkdir()
    for name in ("a_walk", BROKEN[:-4]):
        (folder / f"{name}.npz").write_bytes((clips / f"{name}.npz").read_bytes())
    out = tmp_path / "out"
    out.mkdir()
    base = ["export", folder, "--rig", "mixamo", "-o", out, "--model", tiny_model, "--format", "bvh"]
    res = invoke(_runner(), base, exit_code=1)
    assert _outputs(out) == {"a_walk": refs["a_walk"]}
    assert _status(_runs(out)[0]) == {"a_walk": "done", "c_broken": "failed"}
    # a plain rerun: nothing to do (the failure would fail the same way); still exit 1, the output is missing
    res = invoke(_runner(), base, exit_code=1)
    assert _status(_runs(out)[1]) == {"a_walk": "skipped", "c_broken": "skipped"}
    assert "Skipped" in res.stdout and "1 failed before: c_broken.npz" in _lines(res.stderr)[-1]
    # a new input arrives; --retry-failed runs only the failure
    (folder / "b_squat.npz").write_bytes((clips / "b_squat.npz").read_bytes())
    invoke(_runner(), [*base, "--retry-failed", "--json"], exit_code=1)
    assert _status(_runs(out)[2]) == {"a_walk": "skipped", "b_squat": "skipped", "c_broken": "failed"}
    assert not (out / "b_squat.bvh").exists()
    # the default run picks up the new one only
    invoke(_runner(), base, exit_code=1)
    assert _status(_runs(out)[3]) == {"a_walk": "skipped", "b_squat": "done", "c_broken": "skipped"}
    # an output changed on disk, an option changed, --force: redone
    (out / "a_walk.bvh").write_bytes(b"edited")
    invoke(_runner(), base, exit_code=1)
    assert _status(_runs(out)[4]) == {"a_walk": "done", "b_squat": "skipped", "c_broken": "skipped"}
    assert (out / "a_walk.bvh").read_bytes() == refs["a_walk"]
    invoke(_runner(), [*base, "--smooth", "0.1"], exit_code=1)
    assert _status(_runs(out)[5]) == {"a_walk": "done", "b_squat": "done", "c_broken": "failed"}
    invoke(_runner(), [*base, "--smooth", "0.1", "--force"], exit_code=1)
    assert _status(_runs(out)[6]) == {"a_walk": "done", "b_squat": "done", "c_broken": "failed"}
    res = invoke(_runner(), [*base, "--force", "--retry-failed"], exit_code=2)
    assert "exclude each other" in res.stderr
    # the manifest was only ever appended to: its first run is still its first lines
    assert [r["status"] for r in _runs(out)[0]] == ["done", "failed"]


def test_a_folder_held_by_a_live_batch_is_refused_and_a_stale_lock_taken_over(tmp_path, clips, tiny_model, refs):
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "a_walk.npz").write_bytes((clips / "a_walk.npz").read_bytes())
    out = tmp_path / "out"
    out.mkdir()
    base = ["export", folder, "--rig", "mixamo", "-o", out, "--model", tiny_model, "--format", "bvh"]
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / LOCK).write_text(f"{other.pid} {socket.gethostname()}\n")
        res = invoke(_runner(), base, exit_code=1)
        assert_clean_error(res, "in use by another batch", f"process {other.pid}")
        assert sorted(p.name for p in out.iterdir()) == [LOCK]  # nothing written, the lock kept
    finally:
        other.kill()
        other.wait()
    invoke(_runner(), base)  # the lock of a dead process is taken over
    assert _outputs(out) == {"a_walk": refs["a_walk"]} and not (out / LOCK).exists()


def test_local_pool_gives_the_same_outputs_lines_and_manifest(tmp_path, clips, tiny_model, refs):
    times, seen = {}, {}
    for jobs in ("1", "2"):
        out = tmp_path / f"out{jobs}"
        out.mkdir()
        t0 = time.perf_counter()
        res = _export(clips, out, tiny_model, "--jobs", jobs)
        times[jobs] = time.perf_counter() - t0
        _check_one_bad(res, out, refs)
        js = _export(clips, tmp_path / f"out{jobs}", tiny_model, "--jobs", jobs, "--json", "--force")
        events = [json.loads(ln) for ln in _lines(js.stdout)]
        stages = [json.loads(ln) for ln in _lines(js.stderr) if ln.startswith("{")]
        seen[jobs] = (
            [(e["event"], e.get("input"), e.get("output") and Path(e["output"]).name) for e in events],
            [(e["event"], e.get("stage"), e.get("input")) for e in stages],
        )
        assert _outputs(out) == refs
    assert seen["1"] == seen["2"]
    print(f"\n--jobs 1: {times['1']:.1f} s, --jobs 2: {times['2']:.1f} s (6 clips, {os.cpu_count()} cores)")
    # "not slower" holds where the second core is free (measured 7.4 s against 8.0 s); on a machine
    # shared with other work two of our processes get one core's worth (two serial runs side by side
    # took 2x as long each), so this bound only catches a pool that waits for its workers' start-up
    assert times["2"] < 2.5 * times["1"] + 2.0, times


# --------------------------------------------------------------------------------------------
# Ray on loopback


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def _alive_nodes(ray_exe: Path, address: str, env: dict) -> int:
    res = subprocess.run(
        [str(ray_exe), "status", "--address", address], env=env, capture_output=True, text=True, timeout=60
    )
    text = res.stdout.split("Pending:")[0]
    return len(re.findall(r"^\s*1 node_", text, flags=re.M))


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory, request):
    """A head and one more node on the loopback address, 1 CPU each; stopped when the module's tests are done."""
    try:
        import ray  # noqa: F401, PLC0415
    except ImportError:
        missing('Ray is not installed (pip install "mocanet-anim[cluster]")')
    ray_exe = Path(sys.executable).parent / "ray"
    folder = tmp_path_factory.mktemp("ray")
    token = folder / "auth_token"  # Ray 2.5x+ authenticates every node and driver with a shared token
    token.write_text(secrets.token_hex(32))
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0", OMP_NUM_THREADS="1")
    port = _free_port()
    address = f"{LOOPBACK}:{port}"
    request.addfinalizer(
        lambda: subprocess.run([str(ray_exe), "stop", "--force"], env=env, capture_output=True, timeout=120)
    )
    head = [
        str(ray_exe),
        "start",
        "--head",
        "--node-ip-address",
        LOOPBACK,
        "--port",
        str(port),
        "--num-cpus",
        "1",
        "--include-dashboard",
        "false",
        "--disable-usage-stats",
    ]
    for cmd in (
        head,
        [str(ray_exe), "start", "--address", address, "--node-ip-address", LOOPBACK, "--num-cpus", "1"],
    ):
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    deadline = time.time() + 60
    while _alive_nodes(ray_exe, address, env) < 2:
        assert time.time() < deadline, "the second Ray node did not join"
        time.sleep(1)
    return SimpleNamespace(address=address, env=env)


def test_ray_batch_one_corrupt_clip_fails_alone(tmp_path, ray_cluster, clips, tiny_model, refs):
    out = tmp_path / "out"
    out.mkdir()
    res = _export(clips, out, tiny_model, "--cluster", ray_cluster.address, env=ray_cluster.env)
    _check_one_bad(res, out, refs)
    header = read_manifest(out / MANIFEST)[0]
    assert header["kind"] == "batch" and header["run"] == f"ray {ray_cluster.address}" and header["inputs"] == 6


def test_ray_driver_killed_then_rerun_processes_only_the_rest(tmp_path, ray_cluster, clips, tiny_model, refs):
    out = tmp_path / "out"
    out.mkdir()
    proc = _export(clips, out, tiny_model, "--cluster", ray_cluster.address, env=ray_cluster.env, popen=True)
    try:
        deadline = time.time() + 180
        while time.time() < deadline and proc.poll() is None:
            runs = _runs(out) if (out / MANIFEST).exists() else []
            if runs and any(r["status"] == "done" for r in runs[0]):
                break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.communicate(timeout=60)
    first = _status(_runs(out)[0])
    assert 1 <= len(first) < 6, first  # killed after the first outputs, before the last
    assert (out / LOCK).exists()  # left by the killed driver
    res = _export(clips, out, tiny_model, "--cluster", ray_cluster.address, env=ray_cluster.env)
    assert res.returncode == 1 and "Traceback" not in res.stderr
    second = _status(_runs(out)[1])
    assert set(second) == set(GOOD) | {BROKEN[:-4]}
    assert {k for k, v in second.items() if v == "skipped"} == set(first)
    assert all(second[k] in ("done", "failed") for k in second if k not in first)
    assert _outputs(out) == refs
    assert len([ln for ln in _lines(res.stdout) if ln.startswith("Skipped ")]) == len(first)


def test_ray_worker_killed_during_a_task_is_retried(tmp_path, ray_cluster, clips, tiny_model, refs):
    out = tmp_path / "out"
    out.mkdir()
    proc = _export(clips, out, tiny_model, "--cluster", ray_cluster.address, env=ray_cluster.env, popen=True)
    killed = None
    try:
        deadline = time.time() + 120
        while killed is None and time.time() < deadline and proc.poll() is None:
            ps = subprocess.run(["ps", "-eo", "pid=,args="], capture_output=True, text=True).stdout
            busy = [int(ln.split()[0]) for ln in ps.splitlines() if ln.split()[1:2] == ["ray::ray_task"]]
            if busy:
                killed = busy[0]
                os.kill(killed, signal.SIGKILL)  # a Ray worker process running one of our tasks
            time.sleep(0.05)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed is not None, "no Ray worker was seen running a task"
    res = SimpleNamespace(returncode=proc.returncode, stdout=stdout, stderr=stderr)
    _check_one_bad(res, out, refs)
    workers = {r.get("worker") for r in _runs(out)[0]}
    assert all(not w.endswith(f":{killed}") for w in workers if w), (killed, workers)  # its task ran again elsewhere


# --------------------------------------------------------------------------------------------
# bad input: one line, nothing written


def test_unreachable_cluster_address(tmp_path, clips, tiny_model):
    try:
        import ray  # noqa: F401, PLC0415
    except ImportError:
        missing('Ray is not installed (pip install "mocanet-anim[cluster]")')
    out = tmp_path / "out"
    out.mkdir()
    port = _free_port()
    for addr in (f"{LOOPBACK}:{port}", f"ray://{LOOPBACK}:{port}"):
        res = invoke(
            _runner(),
            ["export", clips, "--rig", "mixamo", "-o", out, "--model", tiny_model, "--cluster", addr],
            exit_code=1,
        )
        assert_clean_error(res, "no Ray cluster answers", f"{LOOPBACK}:{port}")
    res = invoke(
        _runner(),
        ["export", clips, "--rig", "mixamo", "-o", out, "--model", tiny_model, "--cluster", "nowhere"],
        exit_code=1,
    )
    assert_clean_error(res, "--cluster nowhere", "HOST:PORT")
    assert list(out.iterdir()) == []


BLOCK_RAY = """
import sys
class _NoRay:
    def find_spec(self, name, path=None, target=None):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray' (blocked by the test)")
        return None
sys.meta_path.insert(0, _NoRay())
from mocanet_anim.cli import main
sys.argv = ["mocanet-anim"] + sys.argv[1:]
main()
"""


def test_ray_not_installed_names_the_extra(tmp_path, clips, tiny_model):
    out = tmp_path / "out"
    out.mkdir()
    res = subprocess.run(
        [
            sys.executable,
            "-c",
            BLOCK_RAY,
            "export",
            str(clips),
            "--rig",
            "mixamo",
            "-o",
            str(out),
            "--model",
            str(tiny_model),
            "--cluster",
            "auto",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 1, res.stderr
    lines = _lines(res.stderr)
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert 'pip install "mocanet-anim[cluster]"' in lines[0] and lines[0].startswith("Error:")
    assert list(out.iterdir()) == []


# --------------------------------------------------------------------------------------------
# training on two nodes (torchrun on loopback)


def _loss_rows(run: Path) -> list[dict[str, str]]:
    import csv  # noqa: PLC0415

    with open(run / "log.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_torchrun_two_nodes_on_loopback_follows_the_single_process_loss_curve(tiny_config, tmp_path):
    torchrun = Path(sys.executable).parent / "torchrun"
    if not torchrun.exists():
        missing("torchrun is not installed beside the interpreter")
    # gloo on the loopback interface: the processes talk to each other on this machine only
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1", GLOO_SOCKET_IFNAME="lo")
    train = ["-m", "mocanet_anim.cli", "train", "--config", str(tiny_config), "--set", "max_steps=8"]
    single = tmp_path / "single"
    res = subprocess.run(
        [sys.executable, *train, "-o", str(single)], env=env, capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr[-2000:]
    ddp, port = tmp_path / "ddp", _free_port()
    nodes = [
        subprocess.Popen(
            [
                str(torchrun),
                "--nnodes",
                "2",
                "--nproc_per_node",
                "1",
                "--node_rank",
                str(rank),
                "--master_addr",
                LOOPBACK,
                "--master_port",
                str(port),
                *train,
                "-o",
                str(ddp),
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for rank in (0, 1)
    ]
    outs = [p.communicate(timeout=300) for p in nodes]
    for p, (_, err) in zip(nodes, outs):
        assert p.returncode == 0, err[-2000:]
    assert "data-parallel: 2 processes, weights identical" in outs[0][1]
    a, b = _loss_rows(single), _loss_rows(ddp)
    assert [(r["kind"], r["step"]) for r in a] == [(r["kind"], r["step"]) for r in b]
    va, vb = [r for r in a if r["kind"] == "val"], [r for r in b if r["kind"] == "val"]
    assert va[0]["mpjpe"] == vb[0]["mpjpe"]  # step 0: the same untrained model
    la = np.array([float(r["loss_g"]) for r in a if r["kind"] == "train"])
    lb = np.array([float(r["loss_g"]) for r in b if r["kind"] == "train"])
    print(f"\nloss_g single: {np.round(la, 4).tolist()}\nloss_g 2 nodes: {np.round(lb, 4).tolist()}")
    # the same global batch (2 x 2 samples against 1 x 4) but not the same samples (drawn per rank):
    # each point within 40 %, the curve's mean within 15 % (measured: 11-19 % and 0.3 %)
    assert np.all(np.abs(la - lb) <= 0.4 * np.maximum(np.abs(la), np.abs(lb))), (la, lb)
    assert abs(la.mean() - lb.mean()) <= 0.15 * la.mean(), (la, lb)
    assert la[-1] < la[0] and lb[-1] < lb[0]
