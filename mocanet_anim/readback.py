"""Verdicts on a file ``export`` wrote: read back through the format registry, and the glTF / USD
validators when they are installed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mocanet_anim import formats
from mocanet_anim.formats import checks
from mocanet_anim.types import Animation


def start_validator(out: Path) -> checks.GltfValidator | None:
    """The glTF validator started now for the ``.gltf``/``.glb`` ``out`` will be (None for other
    formats, or when it is not installed), so that it has loaded when :func:`check_written` needs it."""
    if out.suffix.lower() not in (".gltf", ".glb"):
        return None
    try:
        return checks.GltfValidator()
    except (checks.ValidatorUnavailable, OSError):
        return None


def check_written(path: Path, anim: Animation | None, validator: checks.GltfValidator | None = None) -> dict[str, Any]:
    """Validators' verdicts on a written file: read back, and the glTF / USD validators when installed.

    ``validator``: one from :func:`start_validator`, used for a glTF file (else one is started now);
    it validates while the file is read back (the path is handed over first unless the caller did).
    """
    if validator is not None and validator.pending:
        validator.submit(path)
    verdict: dict[str, Any] = {}
    ext = path.suffix.lower()
    if anim is not None and ext != ".npz":
        try:
            back = formats.read(path)
            verdict["read_back"] = "ok" if back.num_frames == anim.num_frames else f"{back.num_frames} frames"
        except Exception as exc:  # noqa: BLE001 - the verdict reports any failure
            verdict["read_back"] = f"failed: {exc}"
    if ext in (".gltf", ".glb"):
        try:
            rep = validator.result() if validator is not None else checks.validate_gltf(path)
            n_err = int(rep.get("issues", {}).get("numErrors", 0))
            verdict["gltf_validator"] = "ok" if n_err == 0 else f"{n_err} errors"
        except Exception as exc:  # noqa: BLE001
            verdict["gltf_validator"] = f"not run ({exc})"
    elif ext in (".usda", ".usdc", ".usdz"):
        try:
            problems = checks.validate_usd(path)
            verdict["usd_checker"] = "ok" if not problems else "; ".join(problems[:3])
        except Exception as exc:  # noqa: BLE001
            verdict["usd_checker"] = f"not run ({exc})"
    return verdict
