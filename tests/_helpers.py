"""Helpers shared by the tests (importable as ``_helpers``: ``tests/`` is on pytest's pythonpath)."""

from __future__ import annotations

from pathlib import Path

from click.testing import Result

from mocanet_anim.cli import cli

SHARED_HINT = "../shared/data"


def invoke(runner, args: list[str], exit_code: int = 0) -> Result:
    """Run the CLI in-process and check its exit code; the message says what went wrong."""
    result = runner.invoke(cli, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == exit_code, (
        f"exit {result.exit_code} != {exit_code}\nstdout: {result.stdout}\nstderr: {result.stderr}"
    )
    return result


def assert_clean_error(result: Result, *fragments: str) -> None:
    """A user error: non-zero exit, one line on stderr naming the problem, no traceback."""
    assert result.exit_code != 0
    err = result.stderr.strip()
    assert "Traceback" not in err and "Traceback" not in result.stdout
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected a one-line message, got: {err!r}"
    for frag in fragments:
        assert frag.lower() in lines[0].lower(), f"{frag!r} not in {lines[0]!r}"


def no_new_files(folder: Path, before: set[str]) -> None:
    """Nothing was left behind in ``folder`` (no partial or temporary file)."""
    after = {p.name for p in Path(folder).iterdir()}
    assert after == before, f"files left behind: {sorted(after - before)}"
