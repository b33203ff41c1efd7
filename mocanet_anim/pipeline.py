"""The ``export`` pipeline: a 2D pose track -> 3D joints in the world frame -> an animation on a rig.

:func:`run_pipeline` is the chain; each stage is a plain function on numpy arrays in its own module,
so any of them can be called on its own. In the order the chain calls them:

1. :func:`~mocanet_anim.model.infer.track_to_model_space` -- pose track ``(T, 15, 2)`` pixels (x
   right, y down) -> model 2D ``(T, 15, 2)`` (y up, body height
   :data:`~mocanet_anim.timeseries.REFERENCE_HEIGHT`, the root of frame 0 at the origin).
2. :func:`~mocanet_anim.model.infer.rig_structure_sequence` /
   :func:`~mocanet_anim.model.infer.structure_code` -- the target body: the rig's proportions drawn
   into a 2D sequence with the source's motion (or another person's track) and encoded, ``(256,)``.
3. The lift to ``(T, 15, 3)`` joints in the source camera frame (x image right, y up, z toward the
   viewer), model units, at the network's frame rate and back
   (:func:`~mocanet_anim.model.infer.at_model_rate`, :func:`~mocanet_anim.model.infer.from_model_rate`):
   :func:`~mocanet_anim.model.lifter.lift_windows` with the supervised lifter (``export``'s default;
   stage 2 is skipped, IK gives the rig's proportions), or
   :func:`~mocanet_anim.model.infer.retarget_windows` with MoCaNet: motion and per-frame view from
   the source, structure from the target.
4. :mod:`mocanet_anim.motion.repairs` -- the pose estimator's 3D landmarks blended in
   (:func:`~mocanet_anim.motion.repairs.blend_pose3d`), depth flips undone
   (:func:`~mocanet_anim.motion.repairs.fix_depth_flips`), one length per bone for the whole clip
   (:func:`~mocanet_anim.motion.repairs.steady_limbs`).
5. :mod:`mocanet_anim.motion.world` -- the root path from the 2D hip track and the per-frame body
   scale (:func:`~mocanet_anim.motion.world.root_trajectory`), then up axis and ground plane
   recovered, facing turned to +Z, the ground at ``y = 0``
   (:func:`~mocanet_anim.motion.world.camera_to_world`; world frame: right-handed, Y up, metres of
   the model's body, X to the character's left); ``ground`` root motion is applied here, so
   contacts see the final heights.
6. :mod:`mocanet_anim.motion.feet` / :mod:`mocanet_anim.motion.smoothing` -- planted feet found
   from ankle speed and height on the unsmoothed joints
   (:func:`~mocanet_anim.motion.feet.detect_contacts`), the ground moved under the median planted
   ankle (:func:`~mocanet_anim.motion.world.ground_on_contacts`), Savitzky-Golay smoothing in time
   (:func:`~mocanet_anim.motion.smoothing.smooth_joints`), then each planted ankle held at one point
   (:func:`~mocanet_anim.motion.feet.lock_feet`; after smoothing, so it stays exactly still) at
   the height of the rig's planted ankle above the ground (on the floor: none above, none below;
   no ankle, planted or not, under it);
   ``in-place`` root motion removes the horizontal root path last
   (:func:`~mocanet_anim.motion.world.apply_root_motion_joints`).
7. IK on the rig (:func:`mocanet_anim.rigs.solve_ik`, given the contacts: the planted ankles at the
   rig's rest ankle height on the floor ``y = 0``); the caller writes the animation
   (:mod:`mocanet_anim.formats`) and may measure it (:func:`~mocanet_anim.motion.quality.quality_report`).

The stage names :func:`run_pipeline` reports are :data:`PIPELINE_STAGES`; the whole ``export``
reports :data:`STAGES` (and ``preview`` when it writes one).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError, ModelError
from mocanet_anim.model.infer import (
    at_model_rate,
    from_model_rate,
    retarget_windows,
    rig_structure_sequence,
    structure_code,
    track_to_model_space,
)
from mocanet_anim.model.lifter import NumpyLifter, lift_windows
from mocanet_anim.motion.feet import detect_contacts, lock_feet
from mocanet_anim.motion.repairs import blend_pose3d, fix_depth_flips, steady_limbs
from mocanet_anim.motion.smoothing import smooth_joints
from mocanet_anim.motion.world import (
    ROOT_MOTION_MODES,
    apply_root_motion_joints,
    camera_to_world,
    ground_on_contacts,
    rig_ankle_height,
    root_trajectory,
)
from mocanet_anim.rigs import solve_ik
from mocanet_anim.types import Animation, Joints3D, PoseTrack2D

#: The stages :func:`run_pipeline` reports to its ``stage`` callback, in order (``ik`` only with IK).
PIPELINE_STAGES = ("model", "world", "feet+smooth", "ik")
#: The stages of ``mocanet-anim export`` in order, as its progress events name them: pose extraction,
#: the pipeline's stages, the file written (``preview`` follows when a preview video is asked for).
STAGES = ("pose", *PIPELINE_STAGES, "write")

#: The default weight of the pose estimator's own 3D landmarks in the blend, per lift
#: (``PipelineOptions.pose3d_weight=None``). Chosen on the 32 rendered test clips outside
#: ``benchmarks/bench_blend.py``'s 6 (``--others``): the lifter's export MPJPE is flat from 0.15 to
#: 0.25 and 6 % lower at 0.25 than at 0.5; MoCaNet's is flat from 0.35 to 0.5 and lowest at 0.5 on
#: the 6 and on all 38 (docs/RESULTS_lift.md, "The blend weight").
POSE3D_WEIGHT: dict[str, float] = {"lifter": 0.25, "mocanet": 0.5}

#: ``stage(name, seconds)``: called after each stage of :func:`run_pipeline`.
StageFn = Callable[[str, float], None]


@dataclass(frozen=True)
class PipelineOptions:
    """Settings of :func:`run_pipeline` (defaults are what ``mocanet-anim export`` uses).

    Attributes:
        root_motion: ``full`` (the whole root path), ``in-place`` (horizontal path removed) or
            ``ground`` (horizontal path kept, height set every frame so the lower foot is on the ground).
        foot_lock: detect planted feet and hold them still.
        smooth: Savitzky-Golay window in seconds for the 3D joints (0 turns it off).
        window: frames per model window (a multiple of 8, at least 24).
        overlap: frames shared by neighbouring windows, blended with a cross-fade.
        fov: assumed vertical field of view of the camera in degrees (depth from apparent size).
        contact_speed: an ankle slower than this many body heights per second may be planted
            (why not higher: docs/RESULTS_lift.md, "Planted feet").
        contact_release_speed: a planted ankle stays planted until it is faster than this
            (``detect_contacts``'s ``release``; at ``contact_speed`` or below: one threshold).
        contact_height: ... and lower than this many body heights above the ground.
        depth_flips: repair bones whose depth flips sign for a few frames (:func:`fix_depth_flips`).
        steady_limbs: give each bone one length for the clip, the same left and right
            (:func:`steady_limbs`): planted feet are found, stay on the floor and slide less.
        pose3d_weight: weight in [0, 1] of the pose estimator's own 3D landmarks, when the track
            has them, in each bone's direction (:func:`blend_pose3d`); 0 uses the model alone.
            None: the weight chosen for the lift (:data:`POSE3D_WEIGHT`: 0.25 with the lifter, 0.5
            with MoCaNet; docs/RESULTS_lift.md, "The blend weight").
    """

    root_motion: str = "full"
    foot_lock: bool = True
    smooth: float = 0.2
    window: int = 64
    overlap: int = 32
    fov: float = 55.0
    contact_speed: float = 0.3
    contact_release_speed: float = 0.45
    contact_height: float = 0.08
    depth_flips: bool = True
    steady_limbs: bool = True
    pose3d_weight: float | None = None

    def __post_init__(self) -> None:
        if self.pose3d_weight is not None and not 0.0 <= self.pose3d_weight <= 1.0:
            raise InputError(f"--pose3d-weight must be between 0 and 1, got {self.pose3d_weight}")
        if self.root_motion not in ROOT_MOTION_MODES:
            raise InputError(f"--root-motion must be one of {', '.join(ROOT_MOTION_MODES)}, got {self.root_motion!r}")
        if self.window < 24 or self.window % 8:
            raise InputError(f"window must be a multiple of 8 of at least 24 frames, got {self.window}")
        if not 0 <= self.overlap < self.window:
            raise InputError(f"overlap must be between 0 and the window length - 1, got {self.overlap}")
        if self.smooth < 0:
            raise InputError(f"--smooth must be a non-negative number of seconds, got {self.smooth}")


@dataclass
class PipelineResult:
    """Everything :func:`run_pipeline` produced.

    Attributes:
        joints: final world-frame joints ``(T, 15, 3)`` in the model's units (before IK scaling).
        camera_joints: ``(T, 15, 3)`` camera-frame joints straight from the model (root path added).
        animation: the IK result on the rig (``None`` for the canonical joints output).
        contacts: ``(T, 2)`` bool, right and left foot planted.
        world: facts of the world-frame recovery (tilt, yaw, ground source).
        seconds: wall time per stage.
    """

    joints: np.ndarray
    camera_joints: np.ndarray
    animation: Animation | None
    contacts: np.ndarray
    world: dict[str, Any]
    fps: float
    seconds: dict[str, float] = field(default_factory=dict)


def run_pipeline(
    track: PoseTrack2D,
    model,
    rig,
    options: PipelineOptions | None = None,
    target: PoseTrack2D | None = None,
    stage: StageFn | None = None,
    ik: bool = True,
) -> PipelineResult:
    """Pose track -> world joints -> animation on ``rig``.

    Args:
        track: the source's pose track (pixels).
        model: the network that lifts: a :class:`~mocanet_anim.model.lifter.NumpyLifter`, or a
            MoCaNet model (:class:`~mocanet_anim.model.MoCaNet` or its ONNX runner).
        rig: a :class:`~mocanet_anim.rigs.Rig`; its proportions are the target structure unless
            ``target`` is given.
        options: see :class:`PipelineOptions`.
        target: another person's pose track whose body is used instead of the rig's proportions
            (MoCaNet only: the lifter raises :class:`~mocanet_anim.errors.InputError`).
        stage: called with (stage name, seconds) after each stage.
        ik: run IK on the rig (off: ``animation`` is None; for the 3D-joints output).

    Returns:
        A :class:`PipelineResult`.
    """
    opts = options or PipelineOptions()
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()

    def done(name: str) -> None:
        nonlocal t0
        now = time.perf_counter()
        seconds[name] = seconds.get(name, 0.0) + now - t0
        t0 = now
        if stage is not None:
            stage(name, seconds[name])

    fps = float(track.fps)
    src2d, _ = track_to_model_space(track.keypoints)
    up = None
    model_fps = float(getattr(model, "fps", 30.0))
    if isinstance(model, NumpyLifter):
        if target is not None:
            raise InputError("a body from another video needs the MoCaNet model; add --lift mocanet")
        net = model.for_track(track)  # the packaged lifter hands exact 2D to its exact-2D network
        lifted = lift_windows(
            net,
            at_model_rate(src2d, fps, model_fps),
            opts.window,
            opts.overlap,
            mirror=net.mirror,  # the exact-2D lifter's lift is averaged with its mirror image's
            with_up=net.has_up,  # an up head gives the camera's tilt and roll (the world's up)
        )
        cam, up = lifted if net.has_up else (lifted, None)
    else:
        if target is not None:
            tgt2d, _ = track_to_model_space(target.keypoints)
        else:
            tgt2d = rig_structure_sequence(src2d, rig.canonical_rest_joints())
        s_tgt = structure_code(
            model, at_model_rate(tgt2d, target.fps if target is not None else fps, model_fps), opts.window
        )
        cam = retarget_windows(model, at_model_rate(src2d, fps, model_fps), s_tgt, opts.window, opts.overlap)
    cam = from_model_rate(cam, model_fps, fps, src2d.shape[0])
    weight = opts.pose3d_weight
    if weight is None:
        weight = POSE3D_WEIGHT["lifter" if isinstance(model, NumpyLifter) else "mocanet"]
    pose3d = weight if track.landmarks_3d is not None else 0.0
    if pose3d > 0:
        cam = blend_pose3d(cam, track.landmarks_3d, pose3d)
    if opts.depth_flips:
        cam = fix_depth_flips(cam)
    if opts.steady_limbs:
        cam = steady_limbs(cam)
    done("model")

    path = root_trajectory(track.keypoints, track.image_size, cam, fps, opts.fov)
    cam = cam - cam[:, skeleton.ROOT : skeleton.ROOT + 1] + (path + cam[0, skeleton.ROOT])[:, None]
    ankle_h = rig_ankle_height(rig)
    world, info = camera_to_world(cam, fps, ankle_h, up=up)
    info["pose3d_weight"] = pose3d
    if isinstance(model, NumpyLifter):
        info["lifter"] = net.path.name
    if opts.root_motion == "ground":
        world = apply_root_motion_joints(world, "ground", ankle_h)
    done("world")

    contacts = detect_contacts(world, fps, opts.contact_speed, opts.contact_height, release=opts.contact_release_speed)
    grounded = ground_on_contacts(world, contacts, ankle_h)
    info["ground_offset"] += float(world[0, skeleton.ROOT, 1] - grounded[0, skeleton.ROOT, 1])
    world = grounded
    smoothed = smooth_joints(world, fps, opts.smooth)
    if opts.foot_lock:
        smoothed = lock_feet(smoothed, contacts, fps, floor=ankle_h * skeleton.height(world))
    if opts.root_motion == "in-place":
        smoothed = apply_root_motion_joints(smoothed, "in-place")
    if not np.all(np.isfinite(smoothed)):
        raise ModelError("the 3D joints came out NaN or infinite; the model file is damaged or untrained")
    done("feet+smooth")

    anim = solve_ik(Joints3D(smoothed.astype(np.float32), fps), rig, contacts=contacts) if ik else None
    if ik:
        done("ik")
    return PipelineResult(
        joints=smoothed, camera_joints=cam, animation=anim, contacts=contacts, world=info, fps=fps, seconds=seconds
    )
