"""Motion capture (BVH) to canonical 3D joints.

:func:`load_mocap` reads a BVH file and returns a :class:`~mocanet_anim.types.Joints3D`:
``(T, 15, 3)`` float32 joint positions in metres, world frame right-handed with Y up, the character
facing +Z at its first frame and X to the character's left, the mid-hip of the first frame above
the origin (its height kept).

Which bone of the mocap skeleton is which canonical joint is given by name-matching profiles kept
as data in ``mocanet_anim/data/mocap_profiles.toml`` (CMU cgspeed/DAZ, Bandai Namco, Mixamo).
:func:`detect_profile` picks the profile whose names cover every needed joint. A skeleton no
profile fits (or one given a mapping file) is mapped as a character's is, by the rig name profiles
and then by topology, in any up axis (:mod:`mocanet_anim.mocap_map`); the rest of this docstring
is the profile path's. As MoCaNet always
does, the neck is the midpoint of the shoulders and the mid-hip the midpoint of the hips. The nose is
placed where a 2D pose estimator marks it on a real face: ahead of and above the head joint, as an
offset in the head joint's frame (so it follows the head's rotation), sized from the body.

Frames dropped: profiles of converted files that begin with an added T-pose (cgspeed) drop frame 0,
and the few frames after it that still blend out of the T-pose (joints far faster than the clip's
own motion).

Time: ``start``/``end`` (seconds, counted from the first frame kept) select frames
``start <= t <= end`` (both ends included, as ``convert`` trims 3D-joint files). A requested
``fps`` resamples by linear interpolation of the joint positions in time, on the grid
``t = k / fps``; the facing, the origin and the nose size come from the clip's first kept frame,
so trimmed or resampled loads of one file agree where their times meet.
"""

from __future__ import annotations

import math
import os
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.formats.bvh import BvhData, read_bvh
from mocanet_anim.timeseries import check_frames
from mocanet_anim.types import Joints3D

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PathLike = str | os.PathLike[str]

#: Canonical joints read from a bone (the neck, mid-hip and nose are derived).
MAPPED_JOINTS: tuple[str, ...] = tuple(n for n in skeleton.JOINT_NAMES if n not in ("nose", "neck", "mid_hip"))
#: Every joint a profile must find: the mapped ones and the head (for the nose).
NEEDED_JOINTS: tuple[str, ...] = ("head",) + MAPPED_JOINTS


@dataclass(frozen=True)
class MocapProfile:
    """How one family of mocap skeletons maps onto the canonical joints.

    Attributes:
        name: the profile's name (its table in ``mocap_profiles.toml``).
        description: what skeleton it is for.
        joints: canonical joint name (and ``"head"``) -> candidate bone names, first present wins.
        strip_prefix: a regular expression removed from the start of bone names before matching.
        drop_first_frame: the files carry an added T-pose as frame 0, which is dropped.
        settle_frames: at most this many frames after the T-pose are dropped where the motion still
            blends out of it (see :func:`_settling_frames`).
        settle_speed: m/s; a joint faster than this (and than twice the clip's median) in the
            first ``settle_frames`` steps marks a blend out of the T-pose.
        head_forward: ``(3,)`` the head joint's local axis out of the face.
        head_up: ``(3,)`` the head joint's local axis to the top of the head.
        nose_forward: nose offset along ``head_forward``, as a fraction of the body size.
        nose_up: nose offset along ``head_up``, as a fraction of the body size.
    """

    name: str
    description: str
    joints: dict[str, tuple[str, ...]]
    strip_prefix: str = ""
    drop_first_frame: bool = False
    settle_frames: int = 0
    settle_speed: float = 2.0
    head_forward: tuple[float, float, float] = (0.0, 0.0, 1.0)
    head_up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    nose_forward: float = 0.08
    nose_up: float = 0.03

    def _key(self, bone: str) -> str:
        if self.strip_prefix:
            bone = re.sub(self.strip_prefix, "", bone, count=1)
        return bone.lower()

    def match(self, joint_names: tuple[str, ...] | list[str]) -> tuple[dict[str, int], list[str]]:
        """Match this profile against a skeleton's bone names.

        Returns:
            ``(found, missing)``: needed joint -> bone index for those found, and the needed
            joints with no bone, in canonical order.
        """
        index: dict[str, int] = {}
        for i, n in enumerate(joint_names):
            index.setdefault(self._key(n), i)
        found: dict[str, int] = {}
        missing: list[str] = []
        for joint in NEEDED_JOINTS:
            for cand in self.joints.get(joint, ()):
                i = index.get(self._key(cand))
                if i is not None:
                    found[joint] = i
                    break
            else:
                missing.append(joint)
        return found, missing


def _profile_from_table(name: str, table: dict, where: str) -> MocapProfile:
    try:
        joints = {str(k): tuple(str(v) for v in vs) for k, vs in table["joints"].items()}
        prof = MocapProfile(
            name=name,
            description=str(table.get("description", "")),
            joints=joints,
            strip_prefix=str(table.get("strip_prefix", "")),
            drop_first_frame=bool(table.get("drop_first_frame", False)),
            settle_frames=int(table.get("settle_frames", 0)),
            settle_speed=float(table.get("settle_speed", 2.0)),
            head_forward=tuple(float(x) for x in table.get("head_forward", (0.0, 0.0, 1.0))),
            head_up=tuple(float(x) for x in table.get("head_up", (0.0, 1.0, 0.0))),
            nose_forward=float(table.get("nose_forward", 0.08)),
            nose_up=float(table.get("nose_up", 0.03)),
        )
        re.compile(prof.strip_prefix)
    except (KeyError, TypeError, ValueError, re.error) as exc:
        raise InputError(f"{where}: mocap profile '{name}' is malformed ({type(exc).__name__}: {exc})") from None
    if len(prof.head_forward) != 3 or len(prof.head_up) != 3:
        raise InputError(f"{where}: mocap profile '{name}': head_forward and head_up must be 3 numbers")
    return prof


def read_profiles(path: PathLike | None = None) -> dict[str, MocapProfile]:
    """Read mocap profiles from a TOML file (the built-in ``mocap_profiles.toml`` when ``None``)."""
    if path is None:
        return dict(_builtin_profiles())
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: mocap profile file not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{path}: not a readable TOML file ({exc})") from None
    return {n: _profile_from_table(n, t, str(path)) for n, t in data.get("profiles", {}).items()}


@lru_cache(maxsize=1)
def _builtin_profiles() -> tuple[tuple[str, MocapProfile], ...]:
    text = resources.files("mocanet_anim").joinpath("data", "mocap_profiles.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    return tuple((n, _profile_from_table(n, t, "mocap_profiles.toml")) for n, t in data["profiles"].items())


def profile_names() -> tuple[str, ...]:
    """Names of the built-in mocap profiles, in detection order."""
    return tuple(n for n, _ in _builtin_profiles())


def get_profile(name: str) -> MocapProfile:
    """The built-in profile called ``name`` (``InputError`` naming the known ones otherwise)."""
    profiles = dict(_builtin_profiles())
    if name not in profiles:
        raise InputError(f"unknown mocap profile '{name}'; known profiles: {', '.join(profiles)}")
    return profiles[name]


def detect_profile(bvh: BvhData, profiles: dict[str, MocapProfile] | None = None) -> MocapProfile:
    """Pick the profile whose bone names cover every needed canonical joint.

    Args:
        bvh: the parsed file.
        profiles: candidates in order (the built-in ones when ``None``).

    Raises:
        InputError: no profile matches; the message names the canonical joints that could not be
            found (for the closest profile) and the profiles tried.
    """
    profiles = dict(_builtin_profiles()) if profiles is None else profiles
    best: tuple[int, str, list[str]] | None = None
    for name, prof in profiles.items():
        _, missing = prof.match(bvh.joint_names)
        if not missing:
            return prof
        if best is None or len(missing) < best[0]:
            best = (len(missing), name, missing)
    if best is None:
        raise InputError(f"{bvh.source}: no mocap profiles to match the skeleton against")
    _, name, missing = best
    shown = _joint_list(missing)
    raise InputError(
        f"{bvh.source}: unknown skeleton: cannot find the canonical joints {shown} "
        f"(closest profile '{name}'; profiles tried: {', '.join(profiles)}); "
        "rename the bones or add a profile to mocap_profiles.toml"
    )


def fitting_profile(bvh: BvhData, profiles: dict[str, MocapProfile] | None = None) -> MocapProfile | None:
    """The first profile whose bone names cover every needed joint, or ``None``."""
    for prof in (dict(_builtin_profiles()) if profiles is None else profiles).values():
        if not prof.match(bvh.joint_names)[1]:
            return prof
    return None


def _joint_list(missing: list[str]) -> str:
    return ", ".join("head (the bone the nose hangs from)" if j == "head" else j for j in missing)


# -------------------------------------------------------------------------------------------- load


def _facing_yaw(joints: np.ndarray) -> float:
    """Yaw (radians, about +Y) of a ``(15, 3)`` pose's facing direction, 0 when facing +Z.

    Facing = cross(left, up) with left the horizontal part of (l_hip - r_hip) + (l_shoulder -
    r_shoulder).
    """
    left = (joints[skeleton.L_HIP] - joints[skeleton.R_HIP]) + (
        joints[skeleton.L_SHOULDER] - joints[skeleton.R_SHOULDER]
    )
    # cross(left, (0, 1, 0)) = (-left_z, 0, left_x)
    fx, fz = -left[2], left[0]
    if math.hypot(fx, fz) < 1e-9:
        return 0.0
    return math.atan2(fx, fz)


def _sample_times(n: int, src_fps: float, fps: float, start: float, end: float) -> np.ndarray:
    """Sample times ``k / fps`` with ``start <= t <= end`` inside a clip of ``n`` frames."""
    last = (n - 1) / src_fps
    eps = 1e-9
    k0 = math.ceil(start * fps - eps)
    k1 = math.floor(min(last, end) * fps + eps)
    check_frames(k1 - k0 + 1, fps)
    ks = np.arange(k0, k1 + 1)
    t = ks / fps
    t = t[(t >= start - eps) & (t <= end + eps) & (t <= last + eps)]
    return t


def _settling_frames(canonical, n_frames: int, fps: float, prof: MocapProfile) -> int:
    """How many frames after an added T-pose (frame 0) still blend out of it.

    Looks at the first ``prof.settle_frames`` steps after frame 0: the count is one past the last
    step whose fastest joint moves faster than ``max(prof.settle_speed, 2 x`` the clip's median
    speed over the next half second). Files without such a lead-in lose no frame.
    """
    k = max(int(prof.settle_frames), 0)
    if k == 0:
        return 0
    window = np.arange(1, min(n_frames, 1 + k + 1 + int(round(0.5 * fps))))
    if len(window) < 2:
        return 0
    x = canonical(window)[0]  # (W, 15, 3)
    speed = np.linalg.norm(np.diff(x, axis=0), axis=-1).max(axis=-1) * fps  # (W-1,) m/s
    baseline = float(np.median(speed[k:])) if len(speed) > k else 0.0
    limit = max(float(prof.settle_speed), 2.0 * baseline)
    fast = np.flatnonzero(speed[:k] > limit)
    return int(fast[-1]) + 1 if fast.size else 0


def load_mocap_bvh(
    bvh: BvhData,
    fps: float | None = None,
    start: float | None = None,
    end: float | None = None,
    profile: str | MocapProfile | None = None,
    center: bool = True,
    bone_map: dict[str, str] | None = None,
) -> Joints3D:
    """Canonical joints of a parsed BVH file (see :func:`load_mocap`)."""
    where = bvh.source
    prof: MocapProfile | None = None
    if bone_map is None:
        if profile is None:
            prof = fitting_profile(bvh)
        else:
            prof = get_profile(profile) if isinstance(profile, str) else profile
    src_fps = bvh.fps
    mapped = None
    if prof is None:  # no mocap profile fits (or a --source-map): map the bones as a character's
        from mocanet_anim.mocap_map import map_bvh_skeleton  # noqa: PLC0415

        mapped = map_bvh_skeleton(bvh, explicit=bone_map)

        def canonical(frame_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
            """``(F', 15, 3)`` metres, Y up, the nose placed by the mapped rig."""
            return mapped.joints(bvh, frame_idx), None, None

    else:
        found, missing = prof.match(bvh.joint_names)
        if missing:
            raise InputError(
                f"{where}: the skeleton does not fit mocap profile '{prof.name}': cannot find the canonical "
                f"joints {_joint_list(missing)}; pick another profile or leave it to auto-detection"
            )
        bones = [found[j] for j in NEEDED_JOINTS]
        head = found["head"]

        def canonical(frame_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
            """``(F', 15, 3)`` metres in the file's frame (nose left 0), head position and rotation."""
            pos, rot = bvh.forward_kinematics(joints=bones, frames=frame_idx, rotations_of=[head])
            pos = pos * bvh.scale_to_m
            joints = np.zeros((len(frame_idx), skeleton.NUM_JOINTS, 3))
            for name in MAPPED_JOINTS:
                joints[:, skeleton.JOINT_INDEX[name]] = pos[:, found[name]]
            return skeleton.recompute_neck_and_hip(joints), pos[:, head], rot[:, head]

    first = 0
    if prof is not None and prof.drop_first_frame:
        first = 1
        if bvh.num_frames > 1:
            first += _settling_frames(canonical, bvh.num_frames, src_fps, prof)
    n = bvh.num_frames - first
    if n <= 0:
        raise InputError(
            f"{where}: no frames left (T = 0): the file has {bvh.num_frames} frame(s) and profile "
            f"'{prof.name if prof is not None else ''}' drops the first {first} (an added T-pose"
            + (" and the frames blending out of it)" if first > 1 else ")")
        )
    if fps is not None and (not np.isfinite(fps) or fps <= 0):
        raise InputError(f"fps must be a positive number, got {fps}")
    start_s = 0.0 if start is None else float(start)
    end_s = math.inf if end is None else float(end)
    if not np.isfinite(start_s) or start_s < 0:
        raise InputError(f"{where}: start must be a time of 0 s or more, got {start}")
    if math.isnan(end_s):
        raise InputError(f"{where}: end must be a time in seconds, got {end}")
    if end_s <= start_s:
        raise InputError(f"{where}: empty time range: end ({end} s) must be after start ({start_s:g} s)")
    out_fps = src_fps if fps is None else float(fps)
    times = _sample_times(n, src_fps, out_fps, start_s, end_s)
    if times.size == 0:
        raise InputError(
            f"{where}: the range {start_s:g} s to {'the end' if end is None else f'{end_s:g} s'} selects "
            "no frames (T = 0) of a clip "
            f"{(n - 1) / src_fps:.3f} s long ({n} frames at {src_fps:g} fps); give a range inside the clip"
        )
    # Source frames needed (relative to the first kept frame) and interpolation weights.
    pos_f = times * src_fps
    lo = np.clip(np.floor(pos_f + 1e-6).astype(np.int64), 0, n - 1)
    hi = np.minimum(lo + 1, n - 1)
    w = np.clip(pos_f - lo, 0.0, 1.0)
    w[np.abs(w) < 1e-6] = 0.0
    need = np.unique(np.concatenate([lo, hi[w > 0]]))
    frames = need + first

    joints, head_pos, head_rot = canonical(frames)
    # The clip's first kept frame fixes the body size (for the nose), the facing and the origin,
    # so trimming and resampling do not change them.
    ref = joints[0] if need[0] == 0 else canonical(np.array([first]))[0][0]
    if prof is not None:
        lengths = skeleton.group_lengths(ref)  # (8,) the nose is not used by these groups
        body = float(lengths[4] + lengths[6] + lengths[7])  # spine + thigh + shin
        local_nose = body * (
            prof.nose_forward * np.asarray(prof.head_forward) + prof.nose_up * np.asarray(prof.head_up)
        )
        joints[:, skeleton.NOSE] = head_pos + np.einsum("fij,j->fi", head_rot, local_nose)

    # Interpolate at the sample times (exact copies when the grid falls on frames).
    slot = np.searchsorted(need, lo)
    slot_hi = np.searchsorted(need, np.where(w > 0, hi, lo))
    out = joints[slot] * (1.0 - w)[:, None, None] + joints[slot_hi] * w[:, None, None]

    # Face +Z at the first frame of the clip, mid-hip over the origin (height kept).
    yaw = _facing_yaw(ref)
    c, s = math.cos(-yaw), math.sin(-yaw)
    rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # rotation about +Y by -yaw
    shift = np.zeros(3)
    if center:
        shift = -(rot_y @ ref[skeleton.MID_HIP])
        shift[1] = 0.0
    out = np.einsum("ij,tkj->tki", rot_y, out) + shift

    result = Joints3D(
        joints=out.astype(np.float32),
        fps=out_fps,
        meta={
            "source": where,
            "profile": prof.name if prof is not None else "",
            "units": bvh.units,
            "scale_to_m": bvh.scale_to_m,
            "source_fps": src_fps,
            "dropped_frames": first,
            "yaw_removed_deg": math.degrees(yaw),
            "shift_m": shift.tolist(),
            "start_s": float(times[0]),
        },
    )
    if mapped is not None:
        result.meta.update(mapped.meta())
    return result.validate(where)


def load_mocap(
    path: PathLike,
    fps: float | None = None,
    start: float | None = None,
    end: float | None = None,
    profile: str | MocapProfile | None = None,
    units: str | None = None,
    center: bool = True,
    bone_map: dict[str, str] | PathLike | None = None,
) -> Joints3D:
    """Read a mocap BVH file as canonical 3D joints.

    Args:
        path: a ``.bvh`` file.
        fps: resample to this frame rate (linear interpolation in time); the file's rate when
            ``None``.
        start: first time kept, seconds from the first frame (after an added T-pose is dropped).
        end: last time kept (``start <= t <= end``); to the end when ``None``.
        profile: a built-in profile name (``"cmu_cgspeed"``, ``"bandai_namco"``, ``"mixamo"``) or a
            :class:`MocapProfile`; detected from the bone names when ``None``, and when none fits
            the bones are mapped as a character's are (:mod:`mocanet_anim.mocap_map`).
        units: the file's length unit (``"cm"``, ``"in"``, ``"m"``, ``"mm"``); inferred from the
            figure's size when ``None``.
        center: put the first frame's mid-hip above the origin (its height is kept).
        bone_map: ``{role: bone name}`` or a mapping TOML (``rig inspect -o``): map the bones with
            it (and names/topology for the roles it leaves out) instead of a mocap profile.

    Returns:
        :class:`Joints3D` with ``joints`` ``(T, 15, 3)`` float32 metres, Y up, facing +Z at the
        first frame of the clip. ``meta`` records the profile, units, source fps, the number of
        leading frames dropped, and the transform applied to the file's positions (in metres):
        ``p_out = Ry(-yaw_removed_deg) @ p + shift_m``; for a file mapped as a character's
        (no mocap profile fits, or ``bone_map``) the positions are first turned to Y up
        (``up_axis``), ``profile`` is the rig name profile, ``"topology"`` or ``"map"``, and
        ``joint_bones`` / ``roles`` name the bone of each canonical joint and role.

    Raises:
        InputError: the file is missing or malformed, or no frame is left (T = 0).
        RigError: the skeleton cannot be mapped onto the canonical joints (one line naming the
            roles found and missing, and how to write a mapping file).
    """
    if bone_map is not None and not isinstance(bone_map, dict):
        from mocanet_anim.rigs.mapping import read_mapping_toml  # noqa: PLC0415

        bone_map = read_mapping_toml(bone_map)
    bvh = read_bvh(path, units=units)
    return load_mocap_bvh(bvh, fps=fps, start=start, end=end, profile=profile, center=center, bone_map=bone_map)


def iter_mocap_files(folder: PathLike) -> Iterator[Path]:
    """The ``.bvh`` files under ``folder`` (recursively), in sorted order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: folder not found")
    yield from sorted(p for p in folder.rglob("*") if p.suffix.lower() == ".bvh" and p.is_file())
