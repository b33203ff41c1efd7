"""Test-clip renderer: a cartoon person drawn from a 3D joint sequence, with its true 2D joints.

Input joints are ``(T, 15, 3)`` metres on the canonical skeleton, in the world frame of the
project (right-handed, Y up, the character faces +Z at rest, X to the character's left). A
:class:`Camera` (orthographic or perspective) looks at the figure; :func:`render_frames` draws a
simple person (head with hair and a face, shirt, trousers, limbs with thickness, shoes) with the
painter's algorithm, and :func:`project` gives the ground-truth 2D joints in pixels (x right,
y down) that the drawing was made around. :func:`render_video` writes an H.264 mp4 and returns
those joints as a :class:`~mocanet_anim.types.PoseTrack2D`.

:func:`synthetic_motion` makes simple parametric motions (walk, wave, squat) for fixtures and
samples that need no motion-capture file.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from mocanet_anim import skeleton as sk
from mocanet_anim.errors import InputError
from mocanet_anim.pose.preview import write_mp4
from mocanet_anim.types import Joints3D, PoseTrack2D

PathLike = str | os.PathLike[str]
UP = np.array([0.0, 1.0, 0.0])


# --------------------------------------------------------------------------------------------
# camera


@dataclass(frozen=True)
class Camera:
    """A camera looking at ``target`` from direction (yaw, pitch) at ``distance``.

    Attributes:
        width: image width in pixels. height: image height in pixels.
        yaw: azimuth in degrees about +Y; 0 puts the camera on +Z, seeing the character's front.
        pitch: elevation in degrees; positive looks down from above.
        distance: metres from the target (perspective; orthographic uses it only for depth order).
        target: ``(3,)`` world point at the image centre.
        kind: ``"perspective"`` or ``"orthographic"``.
        fov: vertical field of view in degrees (perspective).
        ortho_height: metres of world shown over the image height (orthographic).
    """

    width: int = 320
    height: int = 320
    yaw: float = 0.0
    pitch: float = 5.0
    distance: float = 4.0
    target: tuple[float, float, float] = (0.0, 0.9, 0.0)
    kind: str = "perspective"
    fov: float = 40.0
    ortho_height: float = 2.4

    def __post_init__(self) -> None:
        if self.kind not in ("perspective", "orthographic"):
            raise ValueError(f"Camera kind must be 'perspective' or 'orthographic', got {self.kind!r}")

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Camera position and its right, up and forward (viewing) unit vectors, world frame."""
        yaw, pitch = np.radians(self.yaw), np.radians(self.pitch)
        back = np.array([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)])
        position = np.asarray(self.target, dtype=np.float64) + self.distance * back
        forward = -back
        right = np.cross(forward, UP)
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        return position, right, up, forward

    @property
    def focal(self) -> float:
        """Pixels per unit of (x / z) for perspective, pixels per metre for orthographic."""
        if self.kind == "perspective":
            return 0.5 * self.height / np.tan(np.radians(self.fov) / 2.0)
        return self.height / self.ortho_height

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels.

        Args:
            points: ``(..., 3)`` metres, world frame.

        Returns:
            ``(..., 2)`` pixels (x right, y down) and ``(...)`` depth in metres along the view.
        """
        pos, right, up, fwd = self.basis()
        rel = np.asarray(points, dtype=np.float64) - pos
        x, y, z = rel @ right, rel @ up, rel @ fwd
        if self.kind == "perspective":
            zc = np.maximum(z, 1e-3)
            u, v = x / zc, y / zc
        else:
            u, v = x, y
        f = self.focal
        uv = np.stack([0.5 * self.width + f * u, 0.5 * self.height - f * v], axis=-1)
        return uv, z

    def pixels_per_metre(self, depth: np.ndarray | float) -> np.ndarray:
        """Scale of a small object at ``depth`` metres, pixels per metre."""
        if self.kind == "perspective":
            return self.focal / np.maximum(np.asarray(depth, dtype=np.float64), 1e-3)
        return np.full(np.shape(depth), self.focal)


def fit_camera(
    joints: np.ndarray,
    width: int = 320,
    height: int = 320,
    yaw: float = 0.0,
    pitch: float = 5.0,
    kind: str = "perspective",
    fill: float = 0.8,
    distance: float | None = None,
    fov: float = 40.0,
) -> Camera:
    """A camera that keeps the whole figure of a sequence in view, filling about ``fill`` of the frame.

    Args:
        joints: ``(T, 15, 3)`` metres.
        width, height: image size in pixels.
        yaw, pitch: viewing direction in degrees (see :class:`Camera`).
        kind: ``"perspective"`` or ``"orthographic"``.
        fill: fraction of the image height (or width) the figure's extent may take.
        distance: camera distance (perspective); None chooses it from the extent.
        fov: vertical field of view in degrees (perspective).
    """
    joints = np.asarray(joints, dtype=np.float64).reshape(-1, sk.NUM_JOINTS, 3)
    lo = joints.reshape(-1, 3).min(axis=0)
    hi = joints.reshape(-1, 3).max(axis=0)
    lo = lo - np.array([0.15, 0.12, 0.15])  # feet and shoes below the ankles, arms' thickness
    hi = hi + np.array([0.15, 0.2, 0.15])  # the head above the nose
    target = 0.5 * (lo + hi)
    probe = Camera(width, height, yaw, pitch, 1.0, tuple(target), "orthographic", fov, 1.0)
    _, right, up, _ = probe.basis()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    ext_x = np.ptp((corners - target) @ right)
    ext_y = np.ptp((corners - target) @ up)
    need = max(ext_y, ext_x * height / width) / fill  # metres over the image height
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    if kind == "orthographic":
        return Camera(width, height, yaw, pitch, 3.0 + radius, tuple(target), kind, fov, need)
    if distance is None:
        distance = 0.5 * need / np.tan(np.radians(fov) / 2.0) + radius
    else:
        fov = float(np.degrees(2.0 * np.arctan(0.5 * need / max(distance - radius, 0.1))))
    return Camera(width, height, yaw, pitch, float(distance), tuple(target), kind, fov, need)


# --------------------------------------------------------------------------------------------
# the figure


@dataclass(frozen=True)
class Style:
    """Colours (RGB) and sizes (metres, for a figure whose :func:`skeleton.height` is 1.45 m)."""

    skin: tuple[int, int, int] = (236, 190, 160)
    hair: tuple[int, int, int] = (70, 45, 30)
    shirt: tuple[int, int, int] = (200, 60, 50)
    trousers: tuple[int, int, int] = (45, 60, 120)
    shoes: tuple[int, int, int] = (40, 35, 35)
    outline: tuple[int, int, int] = (35, 30, 30)
    wall: tuple[int, int, int] = (215, 218, 222)
    floor: tuple[int, int, int] = (170, 160, 150)
    head_radius: float = 0.115
    torso_radius: float = 0.13
    upper_arm_radius: float = 0.05
    forearm_radius: float = 0.04
    thigh_radius: float = 0.075
    shin_radius: float = 0.055


@dataclass
class _Part:
    depth: float
    kind: str  # "capsule", "disk", "poly", "face"
    colour: tuple[int, int, int]
    points: np.ndarray  # pixels
    radius: float = 0.0  # pixels
    extra: dict = field(default_factory=dict)


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else fallback


def _frame_parts(j: np.ndarray, cam: Camera, style: Style, scale: float) -> list[_Part]:
    """The drawing primitives of one frame; ``j`` is ``(15, 3)``."""
    cam_pos, _, _, _ = cam.basis()
    side = _unit(j[sk.L_HIP] - j[sk.R_HIP] + j[sk.L_SHOULDER] - j[sk.R_SHOULDER], np.array([1.0, 0, 0]))
    fwd = _unit(np.cross(side, UP), np.array([0, 0, 1.0]))
    parts: list[_Part] = []

    def px(p: np.ndarray) -> tuple[np.ndarray, float]:
        uv, d = cam.project(p)
        return uv, float(d)

    def capsule(a: np.ndarray, b: np.ndarray, r: float, colour, bias: float = 0.0) -> None:
        (ua, da), (ub, db) = px(a), px(b)
        rad = r * scale * float(cam.pixels_per_metre(0.5 * (da + db)))
        parts.append(_Part(0.5 * (da + db) + bias, "capsule", colour, np.stack([ua, ub]), rad))

    def disk(c: np.ndarray, r: float, colour, bias: float = 0.0, **extra) -> None:
        uc, dc = px(c)
        rad = r * scale * float(cam.pixels_per_metre(dc))
        parts.append(_Part(dc + bias, "disk", colour, uc[None], rad, extra))

    # legs and shoes
    for hip, knee, ankle in ((sk.R_HIP, sk.R_KNEE, sk.R_ANKLE), (sk.L_HIP, sk.L_KNEE, sk.L_ANKLE)):
        capsule(j[hip], j[knee], style.thigh_radius, style.trousers)
        capsule(j[knee], j[ankle], style.shin_radius, style.trousers)
        heel = j[ankle] + scale * (-0.03 * fwd - 0.05 * UP)
        toe = j[ankle] + scale * (0.15 * fwd - 0.06 * UP)
        capsule(heel, toe, 0.045, style.shoes)
    # torso: a quad between shoulders and hips plus a thick spine, drawn as one shirt
    # (the outline passes just outside the shoulder and hip joints, as on a real body)
    ua, th = 0.3 * style.upper_arm_radius * scale, 0.8 * style.thigh_radius * scale
    quad = np.stack(
        [j[sk.R_SHOULDER] - ua * side, j[sk.L_SHOULDER] + ua * side, j[sk.L_HIP] + th * side, j[sk.R_HIP] - th * side]
    )
    uvq, dq = cam.project(quad)
    parts.append(_Part(float(dq.mean()), "poly", style.shirt, uvq))
    chest = j[sk.NECK] + 0.25 * (j[sk.MID_HIP] - j[sk.NECK])
    half_width = 0.5 * float(np.linalg.norm(j[sk.L_SHOULDER] - j[sk.R_SHOULDER])) / scale
    torso_r = min(style.torso_radius, max(0.05, 0.7 * half_width))  # narrow-shouldered figures stay narrow
    capsule(chest, j[sk.MID_HIP] + 0.05 * scale * UP, torso_r, style.shirt, bias=0.01)
    capsule(j[sk.R_SHOULDER], j[sk.L_SHOULDER], 0.06, style.shirt, bias=0.01)
    capsule(j[sk.R_HIP], j[sk.L_HIP], 0.085, style.trousers, bias=0.012)
    # arms and hands
    for sh, el, wr in ((sk.R_SHOULDER, sk.R_ELBOW, sk.R_WRIST), (sk.L_SHOULDER, sk.L_ELBOW, sk.L_WRIST)):
        capsule(j[sh], j[el], style.upper_arm_radius, style.shirt)
        capsule(j[el], j[wr], style.forearm_radius, style.skin)
        hand_dir = _unit(j[wr] - j[el], -UP)
        capsule(j[wr], j[wr] + 0.08 * scale * hand_dir, 0.042, style.skin)
    # neck and head: the head's centre sits behind and above the nose
    head_up = _unit(j[sk.NOSE] - j[sk.NECK], UP)
    head_fwd = _unit(fwd - head_up * float(fwd @ head_up), fwd)
    centre = j[sk.NOSE] - scale * (0.09 * head_fwd - 0.03 * head_up)
    capsule(j[sk.NECK], centre, 0.05, style.skin, bias=0.02)
    r = style.head_radius
    facing = float(head_fwd @ _unit(cam_pos - centre, fwd))
    disk(centre + scale * (0.03 * head_up - 0.035 * head_fwd), r * 1.03, style.hair)
    disk(centre + scale * 0.01 * head_fwd, r, style.skin, facing=facing)
    if facing > 0.15:
        head_side = np.cross(head_up, head_fwd)
        feats = {
            "eyes": [centre + scale * (0.095 * head_fwd + 0.025 * head_up + s * 0.04 * head_side) for s in (-1, 1)],
            "brows": [centre + scale * (0.09 * head_fwd + 0.06 * head_up + s * 0.04 * head_side) for s in (-1, 1)],
            "mouth": [centre + scale * (0.09 * head_fwd - 0.05 * head_up + s * 0.03 * head_side) for s in (-1, 1)],
            "nose": [j[sk.NOSE]],
        }
        uv = {k: cam.project(np.stack(v))[0] for k, v in feats.items()}
        _, dc = px(centre)
        ppm = float(cam.pixels_per_metre(dc)) * scale
        parts.append(_Part(dc - r * 2, "face", style.outline, np.zeros((1, 2)), ppm, {"uv": uv, "facing": facing}))
    return parts


def _draw(canvas: np.ndarray, parts: list[_Part], style: Style) -> None:
    sub = 4  # sub-pixel precision bits for cv2
    k = float(1 << sub)
    for part in sorted(parts, key=lambda p: -p.depth):
        colour = tuple(int(c) for c in part.colour)
        outline = tuple(int(c) for c in style.outline)
        if part.kind == "capsule":
            a, b = (np.rint(part.points * k).astype(np.int64)).tolist()
            t = max(2, int(round(2 * part.radius)))
            cv2.line(canvas, tuple(a), tuple(b), outline, t + 2, cv2.LINE_AA, sub)
            cv2.line(canvas, tuple(a), tuple(b), colour, t, cv2.LINE_AA, sub)
        elif part.kind == "disk":
            c = tuple(np.rint(part.points[0] * k).astype(np.int64).tolist())
            rad = max(1, int(round(part.radius * k)))
            cv2.circle(canvas, c, rad + int(k), outline, -1, cv2.LINE_AA, sub)
            cv2.circle(canvas, c, rad, colour, -1, cv2.LINE_AA, sub)
        elif part.kind == "poly":
            poly = np.rint(part.points * k).astype(np.int32)[None]
            cv2.fillPoly(canvas, poly, colour, cv2.LINE_AA, sub)
        elif part.kind == "face":
            uv = part.extra["uv"]
            ppm = part.radius
            eye_r = max(1, int(round(0.018 * ppm * k)))
            lw = max(1, int(round(0.012 * ppm)))
            for e in uv["eyes"]:
                cv2.circle(
                    canvas,
                    tuple(np.rint(e * k).astype(np.int64).tolist()),
                    int(eye_r * 1.6),
                    (255, 255, 255),
                    -1,
                    cv2.LINE_AA,
                    sub,
                )
                cv2.circle(
                    canvas, tuple(np.rint(e * k).astype(np.int64).tolist()), eye_r, (30, 30, 40), -1, cv2.LINE_AA, sub
                )
            b0, b1 = uv["brows"]
            for b, o in ((b0, 0.4), (b1, 0.4)):
                d = (b1 - b0) * o
                p0, p1 = b - 0.5 * d, b + 0.5 * d
                cv2.line(
                    canvas,
                    tuple(np.rint(p0 * k).astype(np.int64).tolist()),
                    tuple(np.rint(p1 * k).astype(np.int64).tolist()),
                    style.hair,
                    lw + 1,
                    cv2.LINE_AA,
                    sub,
                )
            m0, m1 = uv["mouth"]
            cv2.line(
                canvas,
                tuple(np.rint(m0 * k).astype(np.int64).tolist()),
                tuple(np.rint(m1 * k).astype(np.int64).tolist()),
                (150, 40, 50),
                lw + 1,
                cv2.LINE_AA,
                sub,
            )
            n = uv["nose"][0]
            cv2.circle(
                canvas,
                tuple(np.rint(n * k).astype(np.int64).tolist()),
                max(1, int(eye_r * 0.9)),
                (205, 140, 120),
                -1,
                cv2.LINE_AA,
                sub,
            )


def background(cam: Camera, style: Style = Style()) -> np.ndarray:
    """The backdrop: a wall above the projected horizon of the floor (y = 0), a floor below.

    Returns:
        ``(H, W, 3)`` uint8 RGB.
    """
    img = np.empty((cam.height, cam.width, 3), dtype=np.uint8)
    pos, _, _, fwd = cam.basis()
    far = pos + 50.0 * np.array([fwd[0], 0.0, fwd[2]]) / max(np.hypot(fwd[0], fwd[2]), 1e-6)
    far[1] = 0.0
    horizon = int(np.clip(cam.project(far)[0][1], 0, cam.height))
    rows = np.linspace(0.0, 1.0, cam.height)[:, None]
    wall = np.array(style.wall, dtype=np.float64) * (0.92 + 0.08 * rows)
    floor = np.array(style.floor, dtype=np.float64) * (0.9 + 0.1 * rows)
    img[:horizon] = wall[:horizon, None, :].astype(np.uint8)
    img[horizon:] = floor[horizon:, None, :].astype(np.uint8)
    return img


def _as_array(joints: Joints3D | np.ndarray) -> np.ndarray:
    arr = joints.joints if isinstance(joints, Joints3D) else np.asarray(joints, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (sk.NUM_JOINTS, 3):
        raise InputError(f"render: joints must have shape (T, 15, 3), got {tuple(arr.shape)}")
    if arr.shape[0] == 0:
        raise InputError("render: the joint sequence has no frames")
    return np.asarray(arr, dtype=np.float64)


def project(joints: Joints3D | np.ndarray, camera: Camera) -> np.ndarray:
    """Ground-truth 2D joints of a sequence: ``(T, 15, 3)`` metres → ``(T, 15, 2)`` pixels."""
    return camera.project(_as_array(joints))[0]


def render_frames(joints: Joints3D | np.ndarray, camera: Camera, style: Style = Style()) -> Iterator[np.ndarray]:
    """Draw the figure for each frame.

    Args:
        joints: ``(T, 15, 3)`` metres (or a :class:`Joints3D`).
        camera: the view.
        style: colours and sizes.

    Yields:
        ``(H, W, 3)`` uint8 RGB frames.
    """
    arr = _as_array(joints)
    scale = sk.height(arr) / 1.45
    bg = background(camera, style)
    for frame in arr:
        canvas = bg.copy()
        _draw(canvas, _frame_parts(frame, camera, style, scale), style)
        yield canvas


def render_video(
    joints: Joints3D | np.ndarray,
    path: PathLike,
    camera: Camera,
    fps: float | None = None,
    style: Style = Style(),
    quality: int = 7,
) -> PoseTrack2D:
    """Render a sequence to an mp4 and return its ground-truth 2D track.

    Args:
        joints: ``(T, 15, 3)`` metres, or a :class:`Joints3D` (its fps is used when ``fps`` is None).
        path: the ``.mp4`` to write (atomically).
        camera: the view; odd image sizes are padded by one black pixel in the file.
        fps: frame rate (default: the Joints3D's, else 30).
        style: colours and sizes.
        quality: H.264 quality 0–10.

    Returns:
        The true joints in pixels (confidence 1 inside the image, 0 outside).
    """
    if fps is None:
        fps = joints.fps if isinstance(joints, Joints3D) else 30.0
    gt = project(joints, camera)
    write_mp4(path, render_frames(joints, camera, style), (camera.width, camera.height), fps, quality)
    inside = (gt[..., 0] >= 0) & (gt[..., 0] < camera.width) & (gt[..., 1] >= 0) & (gt[..., 1] < camera.height)
    return PoseTrack2D(
        keypoints=gt, confidence=inside.astype(np.float32), fps=fps, image_size=(camera.width, camera.height)
    )


# --------------------------------------------------------------------------------------------
# parametric motions


def rot_y(deg: np.ndarray) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(np.shape(a) + (3, 3))
    out[..., 0, 0], out[..., 0, 2], out[..., 1, 1], out[..., 2, 0], out[..., 2, 2] = c, s, 1.0, -s, c
    return out


def synthetic_motion(
    kind: str = "walk", frames: int = 60, fps: float = 30.0, turn: float = 0.0, stature: float = 1.0
) -> Joints3D:
    """A simple parametric motion on the canonical skeleton.

    Args:
        kind: ``"walk"`` (in place), ``"wave"`` (right hand), ``"squat"`` or ``"stand"``.
        frames: number of frames T. fps: frame rate.
        turn: degrees the whole figure turns about +Y over the clip (varies the view).
        stature: overall scale (1.0 ≈ a 1.75 m adult).

    Returns:
        :class:`Joints3D` with ``(T, 15, 3)`` metres, facing +Z at the start.
    """
    if kind not in ("walk", "wave", "squat", "stand"):
        raise ValueError(f"unknown synthetic motion {kind!r}; use walk, wave, squat or stand")
    t = np.arange(frames) / fps
    phase = 2 * np.pi * 0.9 * t
    z0 = np.zeros_like(t)
    thigh, shin, spine, neck_len, upper, fore = 0.43, 0.44, 0.5, 0.2, 0.28, 0.26

    def leg_dir(angle_deg: np.ndarray) -> np.ndarray:
        a = np.radians(angle_deg)  # forward swing about X: positive moves the foot to +Z
        return np.stack([z0, -np.cos(a), np.sin(a)], axis=-1)

    def arm_dir(forward_deg: np.ndarray, out_deg: np.ndarray, side: float) -> np.ndarray:
        f, o = np.radians(forward_deg), np.radians(out_deg)
        return np.stack([side * np.sin(o) * np.cos(f), -np.cos(o) * np.cos(f), np.sin(f)], axis=-1)

    swing = np.zeros_like(t)
    knee_r = np.zeros_like(t)
    knee_l = np.zeros_like(t)
    arm_r_f, arm_l_f = np.full_like(t, 5.0), np.full_like(t, 5.0)
    arm_r_o, arm_l_o = np.full_like(t, 10.0), np.full_like(t, 10.0)
    elbow_r, elbow_l = np.full_like(t, 15.0), np.full_like(t, 15.0)
    lean = np.zeros_like(t)
    if kind == "walk":
        swing = 25.0 * np.sin(phase)
        knee_r = 35.0 * np.clip(np.sin(phase + np.pi / 2), 0, None)
        knee_l = 35.0 * np.clip(np.sin(phase - np.pi / 2), 0, None)
        arm_r_f, arm_l_f = -25.0 * np.sin(phase) + 5, 25.0 * np.sin(phase) + 5
    elif kind == "wave":
        arm_r_o = np.full_like(t, 150.0)
        elbow_r = 25.0 + 25.0 * np.sin(2.5 * phase)
        knee_r = knee_l = np.full_like(t, 8.0)
    elif kind == "squat":
        depth = 0.5 - 0.5 * np.cos(phase * 0.8)  # 0..1
        knee_r = knee_l = 100.0 * depth
        lean = 35.0 * depth
        arm_r_f = arm_l_f = 5.0 + 80.0 * depth
        elbow_r = elbow_l = np.full_like(t, 10.0)
    thigh_r, thigh_l = swing + 0.45 * knee_r * (kind == "squat"), -swing + 0.45 * knee_l * (kind == "squat")
    j = np.zeros((frames, sk.NUM_JOINTS, 3))
    j[:, sk.R_HIP] = np.stack([z0 - 0.1, z0, z0], -1)
    j[:, sk.L_HIP] = np.stack([z0 + 0.1, z0, z0], -1)
    j[:, sk.R_KNEE] = j[:, sk.R_HIP] + thigh * leg_dir(thigh_r)
    j[:, sk.L_KNEE] = j[:, sk.L_HIP] + thigh * leg_dir(thigh_l)
    j[:, sk.R_ANKLE] = j[:, sk.R_KNEE] + shin * leg_dir(thigh_r - knee_r)
    j[:, sk.L_ANKLE] = j[:, sk.L_KNEE] + shin * leg_dir(thigh_l - knee_l)
    le = np.radians(lean)
    spine_dir = np.stack([z0, np.cos(le), np.sin(le)], -1)
    j[:, sk.NECK] = spine * spine_dir
    j[:, sk.R_SHOULDER] = j[:, sk.NECK] + np.array([-0.19, -0.02, 0.0])
    j[:, sk.L_SHOULDER] = j[:, sk.NECK] + np.array([0.19, -0.02, 0.0])
    j[:, sk.NOSE] = j[:, sk.NECK] + neck_len * np.stack(
        [z0, np.cos(le) * 0.85, np.sin(le) * 0.85 + 0.5], -1
    ) / np.hypot(0.85, 0.5)
    j[:, sk.R_ELBOW] = j[:, sk.R_SHOULDER] + upper * arm_dir(arm_r_f, arm_r_o, -1.0)
    j[:, sk.L_ELBOW] = j[:, sk.L_SHOULDER] + upper * arm_dir(arm_l_f, arm_l_o, 1.0)
    j[:, sk.R_WRIST] = j[:, sk.R_ELBOW] + fore * arm_dir(arm_r_f + elbow_r, arm_r_o, -1.0)
    j[:, sk.L_WRIST] = j[:, sk.L_ELBOW] + fore * arm_dir(arm_l_f + elbow_l, arm_l_o, 1.0)
    # lift so the lowest ankle sits at 8 cm (the squat's hips drop), turn, scale
    ground = np.minimum(j[:, sk.R_ANKLE, 1], j[:, sk.L_ANKLE, 1])
    j[..., 1] += (0.08 - ground)[:, None]
    j = np.einsum("tij,tkj->tki", rot_y(turn * t / max(t[-1], 1e-9)), j)
    j = sk.recompute_neck_and_hip(j * stature)
    return Joints3D(joints=j.astype(np.float32), fps=fps, meta={"source": f"synthetic:{kind}"})


def with_view(camera: Camera, **changes: object) -> Camera:
    """A copy of ``camera`` with some fields changed (a thin wrapper over ``dataclasses.replace``)."""
    return replace(camera, **changes)
