"""The validators behind the read-back checks: the Khronos glTF validator's whole report comes back."""

from __future__ import annotations

import json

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
