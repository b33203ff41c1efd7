"""The validators behind the read-back checks: the Khronos glTF validator's whole report comes back."""

from __future__ import annotations

import json

import pytest

from mocanet_anim.formats import checks


def test_a_long_glTF_validator_report_comes_back_whole(tmp_path, node_exe):
    """3,000 unused nodes: a report of about 0.9 MB, many times a pipe's buffer, parsed in full."""
    doc = {"asset": {"version": "2.0"}, "nodes": [{"name": f"n{i}"} for i in range(3000)], "scenes": [{"nodes": [0]}]}
    path = tmp_path / "many_nodes.gltf"
    path.write_text(json.dumps(doc))
    report = checks.validate_gltf(path, node=node_exe)
    messages = report["issues"]["messages"]
    assert len(messages) == report["issues"]["numInfos"] + report["issues"]["numHints"] >= 2999
    assert report["issues"]["numErrors"] == 0


def _broken_gltf(path):
    """A glTF whose scene names a node that does not exist: one validator error."""
    path.write_text(json.dumps({"asset": {"version": "2.0"}, "nodes": [{"name": "a"}], "scenes": [{"nodes": [5]}]}))
    return path


def test_a_validator_started_ahead_reports_what_a_fresh_one_does(tmp_path, node_exe):
    """``GltfValidator`` loads before the file exists and is handed its path later: the same report
    as ``validate_gltf``, errors included; it checks one file, and one never used is stopped."""
    v = checks.GltfValidator(node_exe)
    path = _broken_gltf(tmp_path / "broken.gltf")  # written after the validator started
    report = v.validate(path)
    assert report["issues"]["numErrors"] >= 1
    fresh = checks.validate_gltf(path, node=node_exe)
    assert [m["code"] for m in report["issues"]["messages"]] == [m["code"] for m in fresh["issues"]["messages"]]
    with pytest.raises(RuntimeError, match="already been used"):
        v.validate(path)
    w = checks.GltfValidator(node_exe)  # handed the path, then waited for while other work runs
    assert w.pending
    w.submit(path)
    assert not w.pending
    assert w.result()["issues"]["numErrors"] == report["issues"]["numErrors"]
    unused = checks.GltfValidator(node_exe)
    proc = unused._proc
    unused.close()
    assert proc.poll() is not None  # stopped, not left waiting for a path


def test_a_missing_file_is_the_validators_error(tmp_path, node_exe):
    with checks.GltfValidator(node_exe) as v, pytest.raises(RuntimeError, match="cannot read"):
        v.validate(tmp_path / "nothing.glb")
