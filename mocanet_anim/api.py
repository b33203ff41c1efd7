"""The public Python API: one function per stage, typed dataclasses in and out.

Everything here is re-exported from :mod:`mocanet_anim`, so scripts write::

    import mocanet_anim as ma

    joints = ma.load_mocap("walk.bvh")                  # Joints3D (T, 15, 3) metres, Y up, facing +Z
    anim = ma.fit(joints, "mixamo")                     # Animation on the rig
    ma.write(anim, "walk.usda")                         # or .bvh .gltf .glb .usdc .usdz
    ma.author(anim, stage, take="walk")                 # onto an existing USD stage

The stages and their data (``docs/api.md`` has runnable examples):

* :func:`extract`: a video -> :class:`~mocanet_anim.types.PoseTrack2D` (``(T, 15, 2)`` pixels,
  x right, y down; MediaPipe).
* :func:`lift`: a pose track -> :class:`~mocanet_anim.types.Joints3D` (``(T, 15, 3)`` metres,
  world frame: Y up, facing +Z, ground at y = 0), through the trained model.
* :func:`fit`: 3D joints -> :class:`~mocanet_anim.types.Animation` on a rig (analytic IK).
* :func:`animate`: a pose track -> an animation on a rig in one call (``lift`` then ``fit``, what
  ``mocanet-anim export`` runs), with every intermediate result.
* :func:`write` / :func:`read` / :func:`inspect`: BVH, glTF/GLB and USD files.
* :func:`author` / :func:`add_animation_layer`: USD stage authoring (takes as variants, shot
  time codes); see :mod:`mocanet_anim.formats.usd_author`.
* :func:`load_rig`, :func:`load_mocap`, :func:`load_model`, :func:`load_lifter`.
* :func:`canonicalize`, :func:`retarget`: the model's canonical views and motion retargeting on
  camera-frame 2D joints (``(T, 15, 2)`` metres, y up).

Errors a caller can cause are :class:`~mocanet_anim.errors.MocanetError` subclasses with a
one-line message: :class:`~mocanet_anim.errors.InputError` (missing or malformed input),
:class:`~mocanet_anim.errors.RigError` (unknown rig, joints that do not match),
:class:`~mocanet_anim.errors.FormatError` (a file or layer that cannot be written or read),
:class:`~mocanet_anim.errors.ModelError` (a missing or broken model),
:class:`~mocanet_anim.errors.ConfigError` (an unknown option).

Importing this module is light: numpy and the torch-free layers (data types, rigs, formats, motion
stages, the pipeline's chain). pxr, torch and mediapipe are imported by the functions that need them.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, cast

import numpy as np
import numpy.typing as npt

from mocanet_anim import formats
from mocanet_anim.errors import ConfigError, InputError, ModelError
from mocanet_anim.formats.usd_author import add_animation_layer, author
from mocanet_anim.mocap import load_mocap as _load_mocap
from mocanet_anim.model.infer import canonical_form, load_export_model, track_to_model_space
from mocanet_anim.model.infer import retarget as _retarget
from mocanet_anim.model.lifter import NumpyLifter, is_lifter_file, load_export_lifter, load_for_export, resolve_lift
from mocanet_anim.model.onnx import OnnxModel
from mocanet_anim.pipeline import PipelineOptions, PipelineResult, run_pipeline
from mocanet_anim.pose import ExtractOptions, extract_track
from mocanet_anim.rigs import load_rig as _load_rig
from mocanet_anim.rigs import solve_ik
from mocanet_anim.rigs.rig import Rig
from mocanet_anim.types import Animation, Joints3D, PoseTrack2D

if TYPE_CHECKING:  # pragma: no cover
    from mocanet_anim.model.net import MoCaNet

PathLike = str | os.PathLike[str]
#: A float32 array: ``(T, 15, 2)`` 2D or ``(T, 15, 3)`` 3D joints.
FloatArray = npt.NDArray[np.float32]
#: Any numeric array given as input (converted to float32 / float64 inside).
ArrayIn = npt.NDArray[Any]
#: The three canonical forms of :func:`canonicalize`.
CanonicalMode = Literal["view", "structure", "dual"]

__all__ = [
    "ArrayIn",
    "CanonicalMode",
    "FloatArray",
    "add_animation_layer",
    "animate",
    "author",
    "canonicalize",
    "extract",
    "fit",
    "inspect",
    "lift",
    "load_lifter",
    "load_mocap",
    "load_model",
    "load_rig",
    "read",
    "retarget",
    "write",
]


def _check_options(settings: type[Any], what: str, options: dict[str, Any]) -> None:
    """Refuse, with a ConfigError, option names that the dataclass ``settings`` has no field for."""
    known = {f.name for f in dataclasses.fields(settings)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ConfigError(f"{what}: unknown option(s) {', '.join(unknown)}; use {', '.join(sorted(known))}")


# --------------------------------------------------------------------------------------------
# video -> 2D


def extract(video: PathLike, progress: Callable[[int, int, float], None] | None = None, **options: Any) -> PoseTrack2D:
    """Extract the 2D pose track of the person in a video (MediaPipe BlazePose).

    Args:
        video: path of the video file (anything ffmpeg decodes).
        progress: called after each frame with (frames done, frames expected, seconds elapsed).
        **options: fields of :class:`mocanet_anim.pose.ExtractOptions`: ``start`` / ``end``
            (seconds), ``max_side`` (pixels), ``smooth_window`` (seconds), ``smooth_order``,
            ``max_gap`` (seconds), ``min_detection_confidence``, ``min_tracking_confidence``.

    Returns:
        The track: ``keypoints (T, 15, 2)`` float32 pixels of the full-resolution frame (x right,
        y down), ``confidence (T, 15)`` in [0, 1], the video's ``fps`` and ``image_size``; ``meta``
        holds the extraction ``report`` (frames decoded, gaps filled, ...) and its ``warnings``
        (one line each: long gaps, several people, ...).

    Raises:
        ConfigError: an option that :class:`~mocanet_anim.pose.ExtractOptions` does not have.
        InputError: the video cannot be read, has no frames in the range, or nobody is in it.
    """
    _check_options(ExtractOptions, "extract", options)
    track, report = extract_track(video, ExtractOptions(**options), progress=progress)
    track.meta["warnings"] = report.warnings()
    return track


# --------------------------------------------------------------------------------------------
# 2D -> 3D (model)


def load_model(path: PathLike | None = None) -> MoCaNet:
    """Load a trained model (``.safetensors``, as written by ``mocanet-anim train``), in eval mode.

    Args:
        path: the model file; the packaged default model when ``None``.

    Returns:
        The :class:`~mocanet_anim.model.MoCaNet` (torch module, CPU).

    Raises:
        ModelError: no default model is installed, or the file is missing, pickle-based, not a
            mocanet-anim model or corrupt.
    """
    from mocanet_anim.model.net import MoCaNet  # noqa: PLC0415 - imports torch

    model = load_export_model(path, backend="torch")
    if not isinstance(model, MoCaNet):  # pragma: no cover - load_export_model always gives one
        raise ModelError(f"'{path}' did not load as a MoCaNet model")
    return model


def load_lifter(path: PathLike | None = None) -> NumpyLifter:
    """Load the supervised 2D -> 3D lifter ``export`` lifts with (numpy, no torch).

    Args:
        path: a lifter ``.safetensors`` (``python -m mocanet_anim.eval.lifter``), which then lifts
            every track; the packaged one when ``None``, trained on detector-like 2D, which hands
            tracks of exact 2D (every confidence 1, no ``landmarks_3d``) to the packaged exact-2D
            lifter.

    Returns:
        The :class:`~mocanet_anim.model.lifter.NumpyLifter`, callable on ``(N, T, 15, 2)`` 2D windows;
        ``for_track(track)`` gives the network that lifts ``track``.

    Raises:
        InputError: ``path`` does not exist. ModelError: not a lifter file, or damaged.
    """
    return load_export_lifter(path)


def _model(
    model: MoCaNet | OnnxModel | NumpyLifter | PathLike | None, mocanet: bool = False
) -> MoCaNet | OnnxModel | NumpyLifter:
    """A loaded model as it is; a path through :func:`~mocanet_anim.model.lifter.load_for_export` (a
    lifter file or a MoCaNet model, no torch); ``None``: the packaged lifter, or the packaged MoCaNet
    model when ``mocanet`` (a body from another person's track, the canonical view or structure:
    only MoCaNet does those)."""
    if isinstance(model, NumpyLifter):
        if mocanet:
            raise InputError(f"{model.path} is a lifter; another body or the canonical form needs a MoCaNet model")
        return model
    if isinstance(model, OnnxModel):
        return model
    net = sys.modules.get("mocanet_anim.model.net")  # a MoCaNet exists only once torch is imported
    if net is not None and isinstance(model, net.MoCaNet):
        model.eval()
        return cast("MoCaNet", model)
    path = cast("PathLike | None", model)
    if mocanet and path is not None and is_lifter_file(path):
        raise InputError(f"{path} is a lifter; another body or the canonical form needs a MoCaNet model")
    return cast(
        "MoCaNet | OnnxModel | NumpyLifter",
        load_for_export(resolve_lift("mocanet" if mocanet else None, path, False), path),
    )


def _mocanet(model: MoCaNet | OnnxModel | NumpyLifter | PathLike | None) -> MoCaNet | OnnxModel:
    """:func:`_model` for what only MoCaNet does (another body, the canonical view or structure)."""
    net = _model(model, mocanet=True)
    assert not isinstance(net, NumpyLifter)  # refused by _model
    return net


def lift(
    track: PoseTrack2D,
    model: MoCaNet | OnnxModel | NumpyLifter | PathLike | None = None,
    target: Rig | str | PoseTrack2D | None = None,
    **options: Any,
) -> Joints3D:
    """Lift a 2D pose track to 3D joints in the world frame with the trained model.

    By default the packaged supervised lifter lifts ``track`` (:mod:`mocanet_anim.model.lifter`);
    with a MoCaNet model (or when ``target`` is another person's track, which only MoCaNet can
    use) the model's motion and per-frame view come from ``track``, the body (structure) from
    ``target``. When the track has MediaPipe's 3D landmarks (``landmarks_3d``, as ``extract``
    writes), each bone's direction is blended with theirs (``pose3d_weight``: 0.25 with the lifter,
    0.5 with MoCaNet by default; 0 for the network alone); the root path is recovered from the 2D
    hip track, the ground and facing are found, planted feet are held and the result is smoothed
    (:mod:`mocanet_anim.pipeline`).

    Args:
        track: the source's pose track (pixels, x right, y down).
        model: a loaded model or lifter, a ``.safetensors`` path (lifter or MoCaNet model), or
            ``None`` for the packaged lifter (the packaged MoCaNet model when ``target`` is a track).
        target: whose body proportions to use: a rig (:class:`~mocanet_anim.rigs.Rig` or rig name)
            or another person's pose track; the ``canonical`` rig when ``None``.
        **options: fields of :class:`mocanet_anim.pipeline.PipelineOptions` (``root_motion``,
            ``foot_lock``, ``smooth``, ``pose3d_weight``, ``window``, ``overlap``, ``fov``, ...).

    Returns:
        :class:`~mocanet_anim.types.Joints3D`: ``(T, 15, 3)`` float32, world frame (Y up, facing
        +Z, ground at y = 0), in metres of the model's body, at the track's fps; ``meta`` holds
        ``world`` (facts of the world-frame recovery) and ``contacts`` (``(T, 2)`` bool, right and
        left foot planted).

    Raises:
        InputError: a malformed track or a bad option value.
        ConfigError: an unknown option.
        ModelError: no usable model.
        RigError: an unknown rig.
    """
    track.validate("lift")
    _check_options(PipelineOptions, "lift", options)
    opts = PipelineOptions(**options)
    other = target if isinstance(target, PoseTrack2D) else None
    if other is not None:
        other.validate("lift target")
    if isinstance(target, Rig):
        rig = target
    else:
        rig = load_rig("canonical" if target is None or isinstance(target, PoseTrack2D) else target)
    net = _model(model, mocanet=other is not None)
    result = run_pipeline(track, net, rig, opts, target=other, ik=False)
    joints = np.asarray(result.joints, dtype=np.float32)
    return Joints3D(
        joints, float(result.fps), meta={"world": dict(result.world), "contacts": np.asarray(result.contacts)}
    )


def animate(
    track: PoseTrack2D,
    rig: Rig | str,
    model: MoCaNet | OnnxModel | NumpyLifter | PathLike | None = None,
    target: PoseTrack2D | None = None,
    ik: bool = True,
    stage: Callable[[str, float], None] | None = None,
    **options: Any,
) -> PipelineResult:
    """A pose track to an animation on ``rig``: the whole ``export`` pipeline in one call.

    The same stages as :func:`lift` (model, world frame, foot lock, smoothing), the body taken from
    ``rig``'s proportions (or from ``target``, another person's track), then the rig's IK.

    Args:
        track: the source's pose track (pixels, x right, y down).
        rig: the rig (or its name / file) to animate.
        model: a loaded model or lifter, a ``.safetensors`` path (lifter or MoCaNet model), or
            ``None`` for the packaged lifter (the packaged MoCaNet model when ``target`` is given).
        target: another person's pose track whose body to use instead of the rig's proportions
            (MoCaNet only).
        ik: ``False`` stops before the IK (``animation`` is then ``None``).
        stage: called with (stage name, seconds) after each stage, for progress and timing.
        **options: fields of :class:`mocanet_anim.pipeline.PipelineOptions`.

    Returns:
        :class:`mocanet_anim.pipeline.PipelineResult`: ``animation`` on the rig, the world-frame
        ``joints (T, 15, 3)`` (model units), ``camera_joints``, ``contacts (T, 2)``, ``world``
        facts, ``fps`` and ``seconds`` per stage.

    Raises:
        InputError, ConfigError, ModelError, RigError: as :func:`lift`.
    """
    track.validate("animate")
    if target is not None:
        target.validate("animate target")
    _check_options(PipelineOptions, "animate", options)
    the_rig = rig if isinstance(rig, Rig) else load_rig(rig)
    net = _model(model, mocanet=target is not None)
    return run_pipeline(track, net, the_rig, PipelineOptions(**options), target=target, stage=stage, ik=ik)


def _model_input(joints2d: PoseTrack2D | ArrayIn, what: str) -> FloatArray:
    """``(T, 15, 2)`` model units (metres-like, y up) from a pose track (pixels) or an array."""
    if isinstance(joints2d, PoseTrack2D):
        joints2d.validate(what)
        return np.asarray(track_to_model_space(joints2d.keypoints)[0], dtype=np.float32)
    arr = np.asarray(joints2d, dtype=np.float32)
    if arr.ndim != 3 or arr.shape[1:] != (15, 2):
        raise InputError(f"{what}: 2D joints have shape {tuple(arr.shape)}, expected (T, 15, 2)")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what}: 2D joints contain NaN or inf; fill or drop those frames first")
    return arr


def canonicalize(
    joints2d: PoseTrack2D | ArrayIn,
    mode: CanonicalMode = "view",
    model: MoCaNet | OnnxModel | PathLike | None = None,
) -> FloatArray:
    """The model's canonical 3D forms of a 2D sequence.

    * ``"view"``: ``G(E_m(x), E_s(x))`` -- the person's own body and motion, seen from the
      canonical (identity) view.
    * ``"structure"``: ``r(G(E_m(x), s_cano), g(E_v(x)))`` -- the canonical body, in the input's
      per-frame view.
    * ``"dual"``: ``G(E_m(x), s_cano)`` -- canonical body and canonical view.

    Args:
        joints2d: a :class:`~mocanet_anim.types.PoseTrack2D` (pixels; converted to model units),
            or ``(T, 15, 2)`` camera-frame joints in model units (metres, y up), ``T >= 2``.
        mode: ``"view"``, ``"structure"`` or ``"dual"``.
        model: a loaded model, a model path, or ``None`` for the packaged default.

    Returns:
        ``(T, 15, 3)`` float32 joints in metres, camera frame (x right, y up, z toward the viewer),
        the root starting at the input's first root position (depth 0).

    Raises:
        InputError: wrong shape, non-finite values or fewer than 2 frames.
        ConfigError: an unknown mode.
        ModelError: no usable model.
    """
    if mode not in ("view", "structure", "dual"):
        raise ConfigError(f"canonicalize: unknown mode '{mode}'; use view, structure or dual")
    src = _model_input(joints2d, "canonicalize")
    net = _mocanet(model)
    num_frames = src.shape[0]
    if num_frames < 2:
        raise InputError(f"canonicalize: a sequence of {num_frames} frame(s) is too short; give at least 2 frames")
    return canonical_form(net, src, mode)


def retarget(
    source: PoseTrack2D | ArrayIn,
    target: PoseTrack2D | ArrayIn | None = None,
    model: MoCaNet | OnnxModel | PathLike | None = None,
    *,
    canonical_view: bool = False,
    canonical_structure: bool = False,
) -> FloatArray:
    """Motion of ``source`` on the body of ``target``, seen from the source's camera.

    Args:
        source: whose motion (and per-frame view): a pose track (pixels) or ``(T, 15, 2)``
            camera-frame joints in model units (metres, y up).
        target: whose body (structure), likewise (any length); the source's own when ``None``.
        model: a loaded model, a model path, or ``None`` for the packaged default.
        canonical_view: decode in the canonical view instead of the source's per-frame view.
        canonical_structure: use the canonical body ``s_cano`` (``target`` is then ignored).

    Returns:
        ``(T, 15, 3)`` float32 joints in metres, camera frame (x right, y up, z toward the viewer).

    Raises:
        InputError: wrong shapes, non-finite values or fewer than 2 frames.
        ModelError: no usable model.
    """
    src = _model_input(source, "retarget source")
    tgt = None if target is None else _model_input(target, "retarget target")
    out = _retarget(_mocanet(model), src, tgt, canonical_view=canonical_view, canonical_structure=canonical_structure)
    return np.asarray(out, dtype=np.float32)


# --------------------------------------------------------------------------------------------
# 3D -> rig


def load_rig(name_or_path: str | os.PathLike[str]) -> Rig:
    """A built-in rig by name (``canonical``, ``mixamo``, ``smpl``, ``ue5_mannequin``) or a rig TOML file.

    Returns:
        The :class:`~mocanet_anim.rigs.Rig` (bone names, parents, rest offsets in metres, Y up).

    Raises:
        RigError: unknown name (the message lists the built-ins) or a malformed file.
    """
    return _load_rig(name_or_path)


def fit(joints: Joints3D | ArrayIn, rig: Rig | str, fps: float | None = None) -> Animation:
    """Fit canonical 3D joints to a rig: local joint rotations and a root path (analytic IK).

    Args:
        joints: a :class:`~mocanet_anim.types.Joints3D`, or a ``(T, 15, 3)`` array in metres,
            world frame (Y up, facing +Z), canonical joint order.
        rig: a :class:`~mocanet_anim.rigs.Rig` or a rig name / TOML path.
        fps: frames per second (default: the Joints3D's, or 30 for an array).

    Returns:
        An :class:`~mocanet_anim.types.Animation`: ``rotations (T, B, 4)`` local (w, x, y, z),
        ``root_translation (T, 3)`` metres: the input's root path scaled by the rig's leg length
        over the input's (``meta["scale"]``), the rig standing on the floor ``y = 0`` (its planted
        ankles at its rest ankle height, no toe below the floor; ``rigs/README.md``).

    Raises:
        InputError: wrong shape, no frames, non-finite values or a zero-height pose.
        RigError: an unknown rig.
    """
    return solve_ik(joints, rig, fps=fps)


def load_mocap(
    path: PathLike,
    fps: float | None = None,
    start: float | None = None,
    end: float | None = None,
    profile: str | None = None,
    units: str | None = None,
    center: bool = True,
    bone_map: dict[str, str] | PathLike | None = None,
) -> Joints3D:
    """Read a mocap BVH file as canonical 3D joints.

    Args:
        path: a ``.bvh`` file of any human skeleton: CMU/cgspeed, Bandai Namco and Mixamo skeletons
            are recognised by their bone names; any other is mapped like a character file (rig
            name profiles, then the tree's shape and rest geometry), in any up axis.
        fps: resample to this rate (linear in time); the file's rate when ``None``.
        start: first time kept, seconds from the first frame.
        end: last time kept, seconds.
        profile: ``"cmu_cgspeed"``, ``"bandai_namco"`` or ``"mixamo"``; detected when ``None``.
        units: the file's length unit (``"cm"``, ``"in"``, ``"m"``, ``"mm"``); inferred when ``None``.
        center: put the first frame's mid-hip above the origin (its height is kept).
        bone_map: role -> bone name (or a mapping TOML, as ``rig inspect -o`` writes) used instead
            of the name profiles and the topology guess.

    Returns:
        :class:`~mocanet_anim.types.Joints3D`: ``(T, 15, 3)`` float32 metres, Y up, facing +Z at
        the first frame; ``meta`` records how the skeleton was mapped (``profile``, and for a
        mapped skeleton ``joint_bones`` and ``up_axis``).

    Raises:
        InputError: the file is missing or malformed.
        RigError: the skeleton cannot be mapped onto the canonical joints (the message names what is missing).
    """
    return _load_mocap(
        path, fps=fps, start=start, end=end, profile=profile, units=units, center=center, bone_map=bone_map
    )


# --------------------------------------------------------------------------------------------
# files and stages


def write(
    anim: Animation,
    path: PathLike,
    *,
    rig: Rig | None = None,
    units: str | None = None,
    up_axis: str | None = None,
    mesh: bool = True,
) -> list[Path]:
    """Write an animation to a file; the extension picks the format, the write is atomic.

    Args:
        anim: the animation (metres, Y up, facing +Z).
        path: ``.bvh``, ``.gltf`` (with its ``.bin`` beside it), ``.glb``, ``.usda``, ``.usdc`` or
            ``.usdz``.
        rig: the animation's rig; its units and up axis are the defaults.
        units: ``"m"`` or ``"cm"`` (BVH and USD).
        up_axis: ``"Y"`` or ``"Z"`` (USD).
        mesh: include the generated capsule body (glTF and USD).

    Returns:
        The paths written.

    Raises:
        FormatError: unknown extension, an option the format does not take, or a failed write.
        InputError: the output folder is missing or not writable.
    """
    return formats.write(anim, path, rig=rig, units=units, up_axis=up_axis, mesh=mesh)


def read(path: PathLike) -> Animation:
    """Read an animation file (BVH, glTF/GLB, USD, or an animation ``.npz``).

    Returns:
        The :class:`~mocanet_anim.types.Animation` in the toolkit's frame (metres, Y up).

    Raises:
        FormatError: unknown extension, or a truncated, corrupt or foreign file.
        InputError: the file is missing or unreadable.
    """
    return formats.read(path)


def inspect(path: PathLike) -> dict[str, Any]:
    """Summarise an animation file: format, joints, frames, fps, duration and root path length.

    Raises:
        FormatError, InputError: as :func:`read`.
    """
    return formats.inspect(path)
