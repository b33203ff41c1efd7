"""The Blender extension zip ("Motion from Video"), as ``mocanet-anim addon build`` writes it.

The zip holds the add-on package (``blender_manifest.toml`` at its top, ``__init__.py`` and the
modules beside it) with the manifest's ``version`` replaced by the toolkit's ``__version__``, the
one source of truth. Install it in Blender with Edit > Preferences > Get Extensions > Install from
Disk (Blender 4.2 or newer).
"""

from __future__ import annotations

import importlib.util
import io
import re
import zipfile
from pathlib import Path

from mocanet_anim._fsutil import write_bytes_atomic
from mocanet_anim._version import __version__
from mocanet_anim.errors import ConfigError

MANIFEST = "blender_manifest.toml"
_EXCLUDE_DIRS = {"__pycache__", ".git", ".pytest_cache"}
_EXCLUDE_SUFFIXES = {".pyc", ".pyo", ".zip", ".blend1"}
_VERSION_LINE = re.compile(r'^version\s*=\s*"[^"]*"\s*$', re.MULTILINE)


def addon_source() -> Path:
    """The folder of the add-on's sources.

    An installed package carries them as the data-only subpackage ``mocanet_anim._blender_addon``
    (never imported outside Blender); a source checkout has them in ``addons/blender`` beside the
    package.
    """
    try:
        # find_spec, not an import: the add-on's __init__ imports bpy, which only Blender has
        spec = importlib.util.find_spec("mocanet_anim._blender_addon")
    except (ImportError, ValueError):
        spec = None
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        if (Path(folder) / MANIFEST).is_file():
            return Path(folder)
    here = Path(__file__).resolve().parents[1] / "addons" / "blender"
    if (here / MANIFEST).is_file():
        return here
    raise ConfigError(
        "the Blender add-on's sources are missing from this installation (addons/blender); reinstall mocanet-anim"
    )


def manifest_text(source: Path, version: str = __version__) -> str:
    """The manifest with its ``version`` set to ``version``."""
    text = (source / MANIFEST).read_text(encoding="utf-8")
    if not _VERSION_LINE.search(text):
        raise ConfigError(f"{source / MANIFEST} has no 'version = \"...\"' line")
    return _VERSION_LINE.sub(f'version = "{version}"', text, count=1)


def addon_files(source: Path) -> list[Path]:
    """Files that go into the zip, relative to ``source``, sorted."""
    out = []
    for p in sorted(source.rglob("*")):
        rel = p.relative_to(source)
        if p.is_dir() or any(part in _EXCLUDE_DIRS for part in rel.parts) or p.suffix in _EXCLUDE_SUFFIXES:
            continue
        out.append(rel)
    return out


def build_zip(out: Path, source: Path | None = None) -> list[str]:
    """Write the extension zip to ``out`` (atomically); returns the names it holds."""
    source = source or addon_source()
    buf = io.BytesIO()
    names = []
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for rel in addon_files(source):
            name = rel.as_posix()
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))  # reproducible
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            data = manifest_text(source).encode("utf-8") if name == MANIFEST else (source / rel).read_bytes()
            zf.writestr(info, data)
            names.append(name)
    write_bytes_atomic(out, buf.getvalue())
    return names
