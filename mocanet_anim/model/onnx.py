"""The model without torch: an ONNX export of the networks, run with onnxruntime.

``export``, ``extract``, ``retarget`` and ``canonicalize`` run the model through onnxruntime, so
they never import torch (3 s of start-up on a small machine). The ONNX graph is what
:mod:`mocanet_anim.model.infer`'s windowed inference needs, with a dynamic batch and window
length:

* inputs ``joints`` ``(B, W, 15, 2)`` float32 (model 2D, y up) and ``structure`` ``(B, 256)``
  float32 (the structure code to decode with);
* outputs ``code`` ``(B, 256)`` (the pooled structure code of ``joints``), ``slots`` ``(B, W, 15,
  3)`` (``G(E_m(joints), structure)`` turned by ``joints``' per-frame view, denormalised
  learning-space slots: 14 root-relative joints and the root velocity) and ``slots_canonical``
  (the same in the canonical view).

The file sits beside the ``.safetensors`` it came from (``model.safetensors`` ->
``model.onnx``) and records that file's SHA-256 in its metadata, with the training fps and
``s_cano``; a stale or missing ``.onnx`` is rebuilt (torch needed, once) or taken from the cache
folder (:func:`cache_dir`). Make it at packaging time with::

    python -m mocanet_anim.model.onnx mocanet_anim/data/mocanet_default.safetensors

Building needs torch (and no ``onnx`` package: torch's TorchScript exporter writes the file);
running needs only ``onnxruntime`` and numpy.
"""

from __future__ import annotations

import json
import os
import re
import struct
import sys
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim.errors import ModelError

PathLike = str | os.PathLike[str]

OPSET = 17
ONNX_FORMAT = "mocanet-anim onnx"
ONNX_FORMAT_VERSION = 1
DEFAULT_FPS = 30.0
#: onnxruntime threads per session: the graphs are small, one thread is fastest (see benchmarks/bench_export.py)
THREADS = 1


def cache_dir() -> Path:
    """Where converted user models are cached when their own folder is not writable."""
    from mocanet_anim._fsutil import cache_root  # noqa: PLC0415

    return cache_root() / "onnx"


def safetensors_metadata(path: PathLike) -> dict[str, str]:
    """The ``__metadata__`` of a safetensors file, read from its JSON header (no torch, no code run)."""
    try:
        with open(path, "rb") as fh:
            (n,) = struct.unpack("<Q", fh.read(8))
            if n > 100_000_000:
                raise ValueError("header too large")
            header = json.loads(fh.read(n))
    except (OSError, ValueError, struct.error) as exc:
        raise ModelError(f"model file '{path}' is corrupt or not a safetensors file ({exc})") from None
    meta = header.get("__metadata__") or {}
    return {str(k): str(v) for k, v in meta.items()}


def train_fps(meta: dict[str, str]) -> float:
    """The frame rate a model was trained at, from its safetensors metadata (30 when not recorded)."""
    found = re.search(r"^fps = ([0-9.eE+-]+)$", meta.get("config", ""), re.MULTILINE)
    return float(found.group(1)) if found else DEFAULT_FPS


def onnx_path_for(path: PathLike) -> Path:
    """The ``.onnx`` beside a ``.safetensors`` model."""
    return Path(path).with_suffix(".onnx")


# ---------------------------------------------------------------------------------------------- building


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _metadata_props(props: dict[str, str]) -> bytes:
    """``ModelProto.metadata_props`` entries (field 14) as protobuf bytes, to append to a model file.

    Protobuf concatenates repeated fields, so appending them to a serialised model adds them; this
    avoids needing the ``onnx`` package at packaging time.
    """
    out = bytearray()
    for k, v in props.items():
        kb, vb = k.encode(), v.encode()
        entry = b"\x0a" + _varint(len(kb)) + kb + b"\x12" + _varint(len(vb)) + vb
        out += b"\x72" + _varint(len(entry)) + entry
    return bytes(out)


def build_onnx(model_path: PathLike, out: PathLike | None = None) -> Path:
    """Convert a ``.safetensors`` model to ONNX (needs torch); writes ``out`` (default: beside it) atomically.

    Returns:
        The ``.onnx`` path.
    """
    import torch  # noqa: PLC0415

    from mocanet_anim._fsutil import atomic_path, file_sha256  # noqa: PLC0415
    from mocanet_anim.model import space  # noqa: PLC0415
    from mocanet_anim.model.net import load_model  # noqa: PLC0415

    model_path = Path(model_path)
    out = Path(out) if out is not None else onnx_path_for(model_path)
    model = load_model(model_path).eval()
    meta = safetensors_metadata(model_path)

    class Graph(torch.nn.Module):
        def __init__(self, net):
            super().__init__()
            self.net = net

        def forward(self, joints, structure):
            net = self.net
            x = net.joints_to_input(joints)
            code = net.encode_structure(x)[0]
            X = net.decode(net.encode_motion(x), structure)
            canon = space.denormalize(space.from_channels(X, 3), net.mean, net.std)
            Xr = net.rotate(X, net.view_matrices(net.encode_view(x)))
            slots = space.denormalize(space.from_channels(Xr, 3), net.mean, net.std)
            return code, slots, canon

    graph = Graph(model).eval()
    B, W = 2, 64
    joints = torch.randn(B, W, 15, 2)
    structure = torch.randn(B, model.cfg.structure_channels[-1])
    props = {
        "format": ONNX_FORMAT,
        "format_version": str(ONNX_FORMAT_VERSION),
        "source_sha256": file_sha256(model_path),
        "source": model_path.name,
        "fps": repr(train_fps(meta)),
        "s_cano": json.dumps([float(v) for v in model.s_cano.double().tolist()]),
    }
    import warnings  # noqa: PLC0415

    with atomic_path(out, suffix=".onnx") as tmp, torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kwargs: dict[str, Any] = {}
        if "dynamo" in torch.onnx.export.__code__.co_varnames:
            kwargs["dynamo"] = False
        torch.onnx.export(
            graph,
            (joints, structure),
            str(tmp),
            input_names=["joints", "structure"],
            output_names=["code", "slots", "slots_canonical"],
            dynamic_axes={
                "joints": {0: "batch", 1: "frames"},
                "structure": {0: "batch"},
                "code": {0: "batch"},
                "slots": {0: "batch", 1: "frames"},
                "slots_canonical": {0: "batch", 1: "frames"},
            },
            opset_version=OPSET,
            do_constant_folding=True,
            **kwargs,
        )
        with open(tmp, "ab") as fh:
            fh.write(_metadata_props(props))
    return out


# ---------------------------------------------------------------------------------------------- running


class OnnxModel:
    """A MoCaNet model run by onnxruntime: what :mod:`mocanet_anim.model.infer` needs, in numpy.

    Attributes:
        path: the ``.onnx`` file. source: the ``.safetensors`` it was made from.
        fps: the training frame rate. s_cano: ``(256,)`` float32 canonical structure code.
    """

    def __init__(self, path: PathLike, source: PathLike | None = None, threads: int = THREADS) -> None:
        import onnxruntime as ort  # noqa: PLC0415

        self.path = Path(path)
        self.source = Path(source) if source is not None else None
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=so, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise ModelError(f"'{self.path}' is not a usable ONNX model ({str(exc).splitlines()[0]})") from None
        meta = self.session.get_modelmeta().custom_metadata_map
        if meta.get("format") != ONNX_FORMAT:
            raise ModelError(f"'{self.path}' is not a mocanet-anim ONNX model (no model metadata)")
        self.meta = dict(meta)
        self.fps = float(meta.get("fps", DEFAULT_FPS))
        self.s_cano = np.asarray(json.loads(meta["s_cano"]), dtype=np.float32)
        self.structure_channels = int(self.s_cano.shape[0])

    def __repr__(self) -> str:
        return f"OnnxModel({str(self.path)!r})"

    def _run(self, names: list[str], joints: np.ndarray, structure: np.ndarray | None) -> list[np.ndarray]:
        joints = np.ascontiguousarray(joints, dtype=np.float32)
        if structure is None:
            structure = np.zeros((joints.shape[0], self.structure_channels), np.float32)
        structure = np.ascontiguousarray(np.broadcast_to(structure, (joints.shape[0], self.structure_channels)))
        return self.session.run(names, {"joints": joints, "structure": structure.astype(np.float32, copy=False)})

    def structure_codes(self, joints: np.ndarray) -> np.ndarray:
        """``(B, W, 15, 2)`` -> pooled structure codes ``(B, 256)``."""
        return self._run(["code"], joints, None)[0]

    def slots(self, joints: np.ndarray, structure: np.ndarray, view: bool = True) -> np.ndarray:
        """Denormalised slots ``(B, W, 15, 3)`` of ``G(E_m(joints), structure)``, in ``joints``' view
        (``view=True``) or the canonical one."""
        return self._run(["slots" if view else "slots_canonical"], joints, structure)[0]


def _fresh(onnx: Path, sha: str, source: Path) -> OnnxModel | None:
    """The model in ``onnx`` when it exists and was made from the file with this SHA-256."""
    if not onnx.is_file():
        return None
    try:
        m = OnnxModel(onnx, source)
    except ModelError:
        return None
    return m if m.meta.get("source_sha256") == sha else None


def load_onnx_for(model_path: PathLike, convert: bool = True) -> OnnxModel | None:
    """The :class:`OnnxModel` of a ``.safetensors`` model, or None when there is none and it cannot be made.

    Looks beside the file (``X.onnx``) and in :func:`cache_dir` (by the file's SHA-256); a missing
    or stale one is built with torch when ``convert`` and torch is installed (beside the file, or in
    the cache folder when that is not writable).
    """
    try:
        import onnxruntime  # noqa: F401, PLC0415
    except ImportError:
        return None
    from mocanet_anim._fsutil import file_sha256  # noqa: PLC0415

    model_path = Path(model_path)
    sha = file_sha256(model_path)
    beside = onnx_path_for(model_path)
    cached = cache_dir() / f"{sha}.onnx"
    for cand in (beside, cached):
        found = _fresh(cand, sha, model_path)
        if found is not None:
            return found
    if not convert:
        return None
    try:
        import torch  # noqa: F401, PLC0415
    except ImportError:
        return None
    for cand in (beside, cached):
        try:
            cand.parent.mkdir(parents=True, exist_ok=True)
            build_onnx(model_path, cand)
        except (OSError, ModelError):
            continue
        except Exception:  # the exporter failed on this model: fall back to torch
            return None
        return _open(cand, model_path, sha)
    return None


def _open(onnx: Path, source: Path, sha: str) -> OnnxModel:
    m = OnnxModel(onnx, source)
    if m.meta.get("source_sha256") != sha:  # pragma: no cover - checked by _fresh
        raise ModelError(f"'{onnx}' was not made from '{source}'")
    return m


def main(argv: list[str] | None = None) -> int:  # pragma: no cover - a maintainer's command
    import argparse  # noqa: PLC0415

    ap = argparse.ArgumentParser(description="Convert a .safetensors MoCaNet model to ONNX (written beside it).")
    ap.add_argument("model", type=Path, nargs="+", help="the .safetensors model(s)")
    ap.add_argument("-o", "--output", type=Path, default=None, help="the .onnx to write (one model only)")
    ap.add_argument("--check", action="store_true", help="compare with the torch model on random input")
    args = ap.parse_args(argv)
    for m in args.model:
        out = build_onnx(m, args.output)
        line = f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB)"
        if args.check:
            line += f"; max |onnx - torch| = {max_difference(m, out):.2e}"
        print(line)
    return 0


def max_difference(model_path: PathLike, onnx: PathLike, frames: int = 96, batch: int = 3, seed: int = 0) -> float:
    """Largest absolute difference of the three outputs between torch and onnxruntime on random input."""
    import torch  # noqa: PLC0415

    from mocanet_anim.model import space  # noqa: PLC0415
    from mocanet_anim.model.net import load_model  # noqa: PLC0415

    net = load_model(model_path).eval()
    om = OnnxModel(onnx)
    rng = np.random.default_rng(seed)
    joints = rng.normal(0, 0.3, (batch, frames, 15, 2)).astype(np.float32)
    structure = rng.normal(0, 1, (batch, om.structure_channels)).astype(np.float32)
    with torch.no_grad():
        x = net.joints_to_input(torch.from_numpy(joints))
        code = net.encode_structure(x)[0].numpy()
        X = net.decode(net.encode_motion(x), torch.from_numpy(structure))
        canon = space.denormalize(space.from_channels(X, 3), net.mean, net.std).numpy()
        Xr = net.rotate(X, net.view_matrices(net.encode_view(x)))
        slots = space.denormalize(space.from_channels(Xr, 3), net.mean, net.std).numpy()
    diffs = [
        np.abs(om.structure_codes(joints) - code).max(),
        np.abs(om.slots(joints, structure) - slots).max(),
        np.abs(om.slots(joints, structure, view=False) - canon).max(),
    ]
    return float(max(diffs))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
