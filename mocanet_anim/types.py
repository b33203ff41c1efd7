"""Data types that flow between the stages, and their ``.npz`` interchange files.

Three files, as ``docs/conventions.md`` (and the project's design) define them. All are loaded with
``allow_pickle=False``; strings are fixed-width unicode arrays.

* :class:`PoseTrack2D` (``extract`` output): ``keypoints`` float32 ``(T,15,2)`` pixels (x right,
  y down), ``confidence`` float32 ``(T,15)`` in [0, 1], ``fps``, ``image_size`` int ``(2,)`` =
  (width, height), ``joint_names`` ``(15,)``; optionally ``landmarks_3d`` float32 ``(T,15,3)``
  (the pose estimator's own 3D landmarks, metres; readers that do not know it ignore it).
* :class:`Joints3D`: ``joints`` float32 ``(T,15,3)`` metres, world frame (Y up, facing +Z),
  ``fps``, ``joint_names`` ``(15,)``.
* :class:`Animation`: ``joint_names`` ``(B,)``, ``parents`` int ``(B,)`` (-1 for the root; parents
  precede children), ``rest_translations`` ``(B,3)`` metres, ``rest_rotations`` ``(B,4)`` local
  (w,x,y,z), ``rotations`` ``(T,B,4)`` local (w,x,y,z), ``root_translation`` ``(T,3)`` metres,
  ``fps``. World pose of joint b: ``W_b = W_parent · T(rest_translation_b or root_translation) ·
  R(rotations_b)``; the root's translation is ``root_translation`` instead of its rest one.

Every loader validates shapes, dtypes, finite values and (for animations) that parents precede
children, and raises :class:`~mocanet_anim.errors.InputError` with a one-line message otherwise.
"""

from __future__ import annotations

import io
import os
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mocanet_anim import skeleton
from mocanet_anim._fsutil import atomic_path
from mocanet_anim.errors import InputError

# typed in numpy 2, untyped in numpy 1.26: one typed name for both
_write_npy: Callable[..., None] = np.lib.format.write_array

PathLike = str | os.PathLike[str]
Array = NDArray[Any]


# --------------------------------------------------------------------------------------------
# helpers


def _names_array(names: tuple[str, ...] | list[str] | Array) -> Array:
    names = [str(n) for n in names]
    width = max([1] + [len(n) for n in names])
    return np.array(names, dtype=f"<U{width}")


def _check_finite(where: str, key: str, arr: Array) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{where}: '{key}' has a non-finite value (NaN or inf) at index {tuple(int(i) for i in bad)}")


def _check_shape(where: str, key: str, arr: Array, shape: tuple[int | None, ...]) -> None:
    ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{where}: '{key}' has shape {tuple(arr.shape)}, expected {want}")


def _check_float(where: str, key: str, arr: Array) -> Array:
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"{where}: '{key}' has dtype {arr.dtype}, expected a float array")
    return arr


def _check_frames(where: str, n: int) -> None:
    if n == 0:
        raise InputError(f"{where}: the sequence has no frames (T = 0); give a file with at least one frame")


def _check_fps(where: str, fps: float) -> float:
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise InputError(f"{where}: fps must be a positive number, got {fps}")
    return fps


def _article(kind: str) -> str:
    return ("an " if kind[:1].lower() in "aeiou" else "a ") + kind


def _looks_text(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
        head.decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    return b"\0" not in head


def _read_npz(path: PathLike, kind: str, required: tuple[str, ...]) -> dict[str, Array]:
    path = Path(path)
    where = f"{path}"
    if not path.exists():
        raise InputError(f"{where}: file not found")
    if path.is_dir():
        raise InputError(f"{where}: is a folder, expected {_article(kind)} .npz file")
    if not path.is_file():
        raise InputError(
            f"{where}: is not a regular file (a device, pipe or socket); expected {_article(kind)} .npz file"
        )
    try:
        with open(path, "rb") as fh:
            magic = fh.read(6)
    except OSError as exc:
        raise InputError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    if magic == b"\x93NUMPY":
        raise InputError(f"{where}: is a single .npy array, not an npz archive; expected {_article(kind)} .npz file")
    if magic[:4] not in (b"PK\x03\x04", b"PK\x05\x06"):
        what = "empty" if not magic else "a text file" if _looks_text(path) else "another kind of file"
        raise InputError(f"{where}: is not an npz archive ({what}); expected {_article(kind)} .npz file")
    try:
        with np.load(path, allow_pickle=False) as data:
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise InputError(
                    f"{where}: not an .npz archive (a single .npy array?); expected {_article(kind)} .npz file"
                )
            files = set(data.files)
            missing = [k for k in required if k not in files]
            if missing:
                raise InputError(
                    f"{where}: not a {kind} file, missing key(s) {', '.join(missing)} "
                    f"(has: {', '.join(sorted(files)) or 'nothing'})"
                )
            out = {}
            for k in files:
                try:
                    out[k] = data[k]
                except ValueError as exc:
                    if "pickle" in str(exc).lower():
                        raise InputError(
                            f"{where}: key '{k}' holds pickled Python objects, which are never loaded; "
                            "store plain numeric or string arrays"
                        ) from None
                    raise InputError(f"{where}: key '{k}' cannot be read ({exc})") from None
            return out
    except InputError:
        raise
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise InputError(f"{where}: not a readable .npz file ({type(exc).__name__}: {exc})".rstrip()) from None


def _scalar(where: str, key: str, arr: Array) -> float:
    arr = np.asarray(arr)
    if arr.size != 1:
        raise InputError(f"{where}: '{key}' must be a single number, got shape {tuple(arr.shape)}")
    try:
        return float(arr.reshape(()))
    except (TypeError, ValueError):
        raise InputError(f"{where}: '{key}' must be a number, got dtype {arr.dtype}") from None


def _names(where: str, key: str, arr: Array, n: int | None = None) -> tuple[str, ...]:
    arr = np.asarray(arr)
    if arr.dtype.kind not in "US":
        raise InputError(f"{where}: '{key}' must be a string array, got dtype {arr.dtype}")
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        want = f"({n},)" if n is not None else "(N,)"
        raise InputError(f"{where}: '{key}' has shape {tuple(arr.shape)}, expected {want}")
    return tuple(str(s) for s in arr.tolist())


def _save_npz(path: PathLike, arrays: dict[str, Array]) -> Path:
    """Write an uncompressed .npz atomically. Byte-identical for identical arrays."""
    buf = io.BytesIO()
    # np.savez stamps each zip entry with the current time; a fixed stamp makes the bytes depend
    # only on the arrays (same input, byte-identical file)
    with zipfile.ZipFile(buf, mode="w", compression=zipfile.ZIP_STORED) as zf:
        for key, value in arrays.items():
            member = io.BytesIO()
            _write_npy(member, np.asanyarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue())
    with atomic_path(path, suffix=".npz") as tmp:
        tmp.write_bytes(buf.getvalue())
    return Path(path)


def _check_canonical_names(where: str, names: tuple[str, ...]) -> None:
    if tuple(names) != skeleton.JOINT_NAMES:
        raise InputError(
            f"{where}: 'joint_names' must be the 15 canonical joints in MoCaNet order "
            f"({', '.join(skeleton.JOINT_NAMES)}), got {', '.join(names)}"
        )


# --------------------------------------------------------------------------------------------
# pose track


@dataclass
class PoseTrack2D:
    """A 2D pose track in pixels: the output of ``extract``.

    Attributes:
        keypoints: ``(T, 15, 2)`` float32, pixels, x right and y down.
        confidence: ``(T, 15)`` float32 in [0, 1]; 0 marks a joint that was missing and filled.
        fps: frames per second.
        image_size: ``(width, height)`` in pixels.
        joint_names: the canonical joint names.
        meta: extra information (not part of the file format).
        landmarks_3d: optional ``(T, 15, 3)`` float32, the pose estimator's own 3D landmarks
            (metres, hip-centred, x right, y down, z away from the camera: MediaPipe's world
            landmarks), or None. Stored under the optional key ``landmarks_3d``; ``export`` blends
            their bone directions with the model's (``--pose3d-weight``).
    """

    keypoints: Array
    confidence: Array
    fps: float
    image_size: tuple[int, int]
    joint_names: tuple[str, ...] = skeleton.JOINT_NAMES
    meta: dict[str, Any] = field(default_factory=dict)
    landmarks_3d: Array | None = None

    KIND = "pose-track"
    KEYS = ("keypoints", "confidence", "fps", "image_size", "joint_names")

    def __post_init__(self) -> None:
        self.keypoints = np.asarray(self.keypoints, dtype=np.float32)
        self.confidence = np.asarray(self.confidence, dtype=np.float32)
        if self.landmarks_3d is not None:
            self.landmarks_3d = np.asarray(self.landmarks_3d, dtype=np.float32)
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        self.joint_names = tuple(self.joint_names)

    @property
    def num_frames(self) -> int:
        return int(self.keypoints.shape[0])

    def validate(self, where: str = "pose track") -> PoseTrack2D:
        t = self.keypoints.shape[0] if self.keypoints.ndim else 0
        _check_shape(where, "keypoints", self.keypoints, (None, skeleton.NUM_JOINTS, 2))
        _check_frames(where, t)
        _check_shape(where, "confidence", self.confidence, (t, skeleton.NUM_JOINTS))
        _check_finite(where, "keypoints", self.keypoints)
        _check_finite(where, "confidence", self.confidence)
        if self.confidence.min() < 0 or self.confidence.max() > 1:
            raise InputError(f"{where}: 'confidence' must lie in [0, 1]")
        self.fps = _check_fps(where, self.fps)
        if min(self.image_size) <= 0:
            raise InputError(f"{where}: 'image_size' must be two positive integers (width, height)")
        _check_canonical_names(where, self.joint_names)
        if self.landmarks_3d is not None:
            _check_shape(where, "landmarks_3d", self.landmarks_3d, (t, skeleton.NUM_JOINTS, 3))
            _check_finite(where, "landmarks_3d", self.landmarks_3d)
        return self

    def select(self, frames: Array) -> PoseTrack2D:
        """The track restricted to ``frames`` (indices or a boolean mask), 3D landmarks included."""
        lm = None if self.landmarks_3d is None else self.landmarks_3d[frames]
        return PoseTrack2D(
            self.keypoints[frames],
            self.confidence[frames],
            self.fps,
            self.image_size,
            self.joint_names,
            landmarks_3d=lm,
        )

    def save(self, path: PathLike) -> Path:
        self.validate(str(path))
        arrays: dict[str, Array] = {
            "keypoints": self.keypoints.astype(np.float32),
            "confidence": self.confidence.astype(np.float32),
            "fps": np.array(self.fps, dtype=np.float64),
            "image_size": np.array(self.image_size, dtype=np.int64),
            "joint_names": _names_array(self.joint_names),
        }
        if self.landmarks_3d is not None:
            arrays["landmarks_3d"] = self.landmarks_3d.astype(np.float32)
        return _save_npz(path, arrays)

    @classmethod
    def load(cls, path: PathLike) -> PoseTrack2D:
        where = str(path)
        d = _read_npz(path, cls.KIND, cls.KEYS)
        size = np.asarray(d["image_size"])
        if size.shape != (2,) or not np.issubdtype(size.dtype, np.number):
            raise InputError(f"{where}: 'image_size' must be 2 integers (width, height), got shape {tuple(size.shape)}")
        track = cls(
            keypoints=_check_float(where, "keypoints", d["keypoints"]),
            confidence=_check_float(where, "confidence", d["confidence"]),
            fps=_scalar(where, "fps", d["fps"]),
            image_size=(int(size[0]), int(size[1])),
            joint_names=_names(where, "joint_names", d["joint_names"]),
            landmarks_3d=_check_float(where, "landmarks_3d", d["landmarks_3d"]) if "landmarks_3d" in d else None,
        )
        return track.validate(where)


# --------------------------------------------------------------------------------------------
# 3D joints


@dataclass
class Joints3D:
    """A 3D joint sequence on the canonical skeleton.

    Attributes:
        joints: ``(T, 15, 3)`` float32 metres, world frame (Y up, facing +Z).
        fps: frames per second.
        joint_names: the canonical joint names.
        meta: extra information (not part of the file format), e.g. the source file.
    """

    joints: Array
    fps: float
    joint_names: tuple[str, ...] = skeleton.JOINT_NAMES
    meta: dict[str, Any] = field(default_factory=dict)

    KIND = "3D-joints"
    KEYS = ("joints", "fps", "joint_names")

    def __post_init__(self) -> None:
        self.joints = np.asarray(self.joints, dtype=np.float32)
        self.joint_names = tuple(self.joint_names)

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    def validate(self, where: str = "3D joints") -> Joints3D:
        _check_shape(where, "joints", self.joints, (None, skeleton.NUM_JOINTS, 3))
        _check_frames(where, self.joints.shape[0])
        _check_finite(where, "joints", self.joints)
        self.fps = _check_fps(where, self.fps)
        _check_canonical_names(where, self.joint_names)
        return self

    def save(self, path: PathLike) -> Path:
        self.validate(str(path))
        return _save_npz(
            path,
            {
                "joints": self.joints.astype(np.float32),
                "fps": np.array(self.fps, dtype=np.float64),
                "joint_names": _names_array(self.joint_names),
            },
        )

    @classmethod
    def load(cls, path: PathLike) -> Joints3D:
        where = str(path)
        d = _read_npz(path, cls.KIND, cls.KEYS)
        j = cls(
            joints=_check_float(where, "joints", d["joints"]),
            fps=_scalar(where, "fps", d["fps"]),
            joint_names=_names(where, "joint_names", d["joint_names"]),
        )
        return j.validate(where)


# --------------------------------------------------------------------------------------------
# animation


@dataclass
class Animation:
    """Local joint rotations of a named rig over time.

    Attributes:
        joint_names: ``(B,)`` bone names (the rig's own, e.g. ``mixamorig:Hips``).
        parents: ``(B,)`` parent index of each bone, -1 for the root; parents precede children.
        rest_translations: ``(B, 3)`` local rest offsets from the parent, metres.
        rest_rotations: ``(B, 4)`` local rest rotations (w, x, y, z).
        rotations: ``(T, B, 4)`` local rotations (w, x, y, z), replacing the rest rotations.
        root_translation: ``(T, 3)`` the root's local translation, metres (replaces its rest one).
        fps: frames per second.
        meta: extra information (not part of the file format), e.g. ``rig`` (the rig's name).
    """

    joint_names: tuple[str, ...]
    parents: Array
    rest_translations: Array
    rest_rotations: Array
    rotations: Array
    root_translation: Array
    fps: float
    meta: dict[str, Any] = field(default_factory=dict)

    KIND = "animation"
    KEYS = ("joint_names", "parents", "rest_translations", "rest_rotations", "rotations", "root_translation", "fps")

    def __post_init__(self) -> None:
        self.joint_names = tuple(str(n) for n in self.joint_names)
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.rest_translations = np.asarray(self.rest_translations, dtype=np.float64)
        self.rest_rotations = np.asarray(self.rest_rotations, dtype=np.float64)
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        self.root_translation = np.asarray(self.root_translation, dtype=np.float64)

    def rest_pose(self) -> Animation:
        """A one-frame animation holding the rest pose (rest rotations, rest root translation)."""
        return Animation(
            self.joint_names,
            self.parents,
            self.rest_translations,
            self.rest_rotations,
            self.rest_rotations[None],
            self.rest_translations[:1],
            self.fps,
        )

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def num_bones(self) -> int:
        return len(self.joint_names)

    def validate(self, where: str = "animation") -> Animation:
        b = len(self.joint_names)
        if b == 0:
            raise InputError(f"{where}: the animation has no bones")
        if len(set(self.joint_names)) != b:
            dup = sorted({n for n in self.joint_names if self.joint_names.count(n) > 1})
            raise InputError(f"{where}: duplicate bone name(s) {', '.join(dup)}")
        _check_shape(where, "parents", self.parents, (b,))
        _check_shape(where, "rest_translations", self.rest_translations, (b, 3))
        _check_shape(where, "rest_rotations", self.rest_rotations, (b, 4))
        _check_shape(where, "rotations", self.rotations, (None, b, 4))
        t = self.rotations.shape[0]
        _check_frames(where, t)
        _check_shape(where, "root_translation", self.root_translation, (t, 3))
        for key in ("rest_translations", "rest_rotations", "rotations", "root_translation"):
            _check_finite(where, key, getattr(self, key))
        if self.parents[0] != -1:
            raise InputError(f"{where}: the first bone '{self.joint_names[0]}' must be the root (parent -1)")
        for i, p in enumerate(self.parents.tolist()):
            if i > 0 and not (0 <= p < i):
                raise InputError(
                    f"{where}: bone {i} '{self.joint_names[i]}' has parent {p}; parents must precede children "
                    "and there is one root"
                )
        for key in ("rest_rotations", "rotations"):
            norms = np.linalg.norm(getattr(self, key), axis=-1)
            if np.any(np.abs(norms - 1.0) > 1e-3):
                raise InputError(f"{where}: '{key}' holds quaternions that are not unit length")
        self.fps = _check_fps(where, self.fps)
        return self

    def save(self, path: PathLike) -> Path:
        self.validate(str(path))
        return _save_npz(
            path,
            {
                "joint_names": _names_array(self.joint_names),
                "parents": self.parents.astype(np.int64),
                "rest_translations": self.rest_translations.astype(np.float64),
                "rest_rotations": self.rest_rotations.astype(np.float64),
                "rotations": self.rotations.astype(np.float64),
                "root_translation": self.root_translation.astype(np.float64),
                "fps": np.array(self.fps, dtype=np.float64),
            },
        )

    @classmethod
    def load(cls, path: PathLike) -> Animation:
        where = str(path)
        d = _read_npz(path, cls.KIND, cls.KEYS)
        parents = np.asarray(d["parents"])
        if not np.issubdtype(parents.dtype, np.integer):
            raise InputError(f"{where}: 'parents' must be an integer array, got dtype {parents.dtype}")
        anim = cls(
            joint_names=_names(where, "joint_names", d["joint_names"]),
            parents=parents,
            rest_translations=_check_float(where, "rest_translations", d["rest_translations"]),
            rest_rotations=_check_float(where, "rest_rotations", d["rest_rotations"]),
            rotations=_check_float(where, "rotations", d["rotations"]),
            root_translation=_check_float(where, "root_translation", d["root_translation"]),
            fps=_scalar(where, "fps", d["fps"]),
        )
        return anim.validate(where)


def load_any(path: PathLike) -> PoseTrack2D | Joints3D | Animation:
    """Load whichever of the three interchange files ``path`` is, judged by its keys."""
    where = str(path)
    d = _read_npz(path, "interchange", ())
    keys = set(d)
    if "keypoints" in keys:
        return PoseTrack2D.load(path)
    if "joints" in keys:
        return Joints3D.load(path)
    if "rotations" in keys:
        return Animation.load(path)
    raise InputError(
        f"{where}: not a pose-track, 3D-joints or animation file (expected a 'keypoints', 'joints' or "
        f"'rotations' key; has: {', '.join(sorted(keys)) or 'nothing'})"
    )
