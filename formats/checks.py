"""Conformance checks run on written files: the Khronos glTF validator and OpenUSD's validators.

The glTF validator is the ``gltf-validator`` npm package installed in ``formats/conformance``
(``npm ci --prefix formats/conformance``) and run by ``validate_gltf.js`` with node. USD files are
checked with every validator registered in ``pxr.UsdValidation`` (usd-core 26 has no
``usdchecker`` command).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

from mocanet_anim.formats.usd import validate_stage

#: The folder holding the validator's package.json, lockfile and runner script.
CONFORMANCE_DIR = Path(__file__).resolve().parent / "conformance"
VALIDATOR_SCRIPT = CONFORMANCE_DIR / "validate_gltf.js"


class ValidatorUnavailable(RuntimeError):
    """node or the npm package is not installed."""


class GltfValidator:
    """The Khronos validator started ahead of the file it checks: node and the validator load (about
    0.2 s) while the file is still being made, then :meth:`validate` (or :meth:`submit`, then
    :meth:`result`) hands it the path. One file per instance; :meth:`close` (or leaving a ``with``
    block) stops one that was not waited for.

    Raises:
        ValidatorUnavailable: node or ``formats/conformance/node_modules`` is missing.
    """

    def __init__(self, node: str | None = None) -> None:
        if not (CONFORMANCE_DIR / "package.json").is_file():  # a wheel holds no formats/conformance
            raise ValidatorUnavailable(
                "gltf-validator comes with a source checkout (formats/conformance); this install has none"
            )
        node = node or shutil.which("node")
        if node is None:
            raise ValidatorUnavailable("node is not on PATH")
        if not (CONFORMANCE_DIR / "node_modules" / "gltf-validator").is_dir():
            raise ValidatorUnavailable(f"gltf-validator is not installed: run npm ci --prefix {CONFORMANCE_DIR}")
        self._path: Path | None = None
        self._proc: subprocess.Popen[str] | None = subprocess.Popen(
            [node, str(VALIDATOR_SCRIPT), "-"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    @property
    def pending(self) -> bool:
        """True until a file has been handed over."""
        return self._proc is not None and self._path is None

    def submit(self, path: str | Path) -> None:
        """Hand over the file: it is validated while the caller does other work; :meth:`result` waits."""
        proc = self._proc
        if proc is None or proc.stdin is None or self._path is not None:
            raise RuntimeError("this validator has already been used; start another")
        self._path = Path(path)
        try:
            proc.stdin.write(str(self._path.resolve()) + "\n")
            proc.stdin.close()
        except OSError:  # it died: result() reports how
            pass
        proc.stdin = None  # closed: communicate() only reads

    def result(self, timeout: float = 120.0) -> dict[str, Any]:
        """The JSON report on the submitted file."""
        proc, self._proc, path = self._proc, None, self._path
        if proc is None or path is None:
            raise RuntimeError("no file was submitted to this validator" if proc else "this validator has been used")
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            raise RuntimeError(f"validator timed out on {path} after {timeout:g} s") from None
        if proc.returncode not in (0, 1):
            raise RuntimeError(f"validator failed on {path}: {err.strip()}")
        return json.loads(out)

    def validate(self, path: str | Path, timeout: float = 120.0) -> dict[str, Any]:
        """The JSON report on ``path`` (a ``.gltf``'s buffers are read from beside it)."""
        self.submit(path)
        return self.result(timeout)

    def close(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None:
            proc.kill()
            proc.communicate()

    def __enter__(self) -> GltfValidator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def validate_gltf(path: str | Path, node: str | None = None, timeout: float = 120.0) -> dict[str, Any]:
    """Validate a ``.gltf``/``.glb`` with the Khronos validator.

    Args:
        path: the file (a ``.gltf``'s buffers are read from beside it).
        node: the node executable (default: the one on PATH).
        timeout: seconds before giving up.

    Returns:
        The validator's JSON report (``report["issues"]["numErrors"]`` etc.).

    Raises:
        ValidatorUnavailable: node or ``formats/conformance/node_modules`` is missing.
    """
    with GltfValidator(node) as v:
        return v.validate(path, timeout)


def gltf_messages(report: dict[str, Any], severity: int | None = None) -> list[tuple[str, str, str]]:
    """``(code, message, pointer)`` of the report's messages (severity 0 error, 1 warning, 2 info, 3 hint)."""
    out = []
    for m in report.get("issues", {}).get("messages", []):
        if severity is None or m.get("severity") == severity:
            out.append((m.get("code", ""), m.get("message", ""), m.get("pointer", "")))
    return out


def validate_usd(path: str | Path) -> list[str]:
    """Errors from every registered ``pxr.UsdValidation`` validator (empty when the file passes).

    Returns:
        One ``"<validator>: <message>"`` line per error.
    """
    return validate_stage(path)
