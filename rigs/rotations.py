"""Rotation conversions in numpy (float64), vectorised over any leading dimensions.

Conventions (the project's, stated once here):

* Matrices act on column vectors: ``p' = R @ p``. Frames are right-handed.
* Quaternions are ``(w, x, y, z)``, real part first, unit length. ``q`` and ``-q`` are the same
  rotation; :func:`quat_continuity` aligns the signs of a sequence along time.
* The 6D representation is the first two **columns** of ``R`` concatenated:
  ``(R[:,0], R[:,1])`` -> ``(..., 6)``; it is turned back into ``R`` by Gram–Schmidt (Zhou et al. 2019).
* Angles are radians unless a function says ``degrees=True``.
* Euler angles follow BVH: a joint whose channels read ``Zrotation Xrotation Yrotation`` has
  ``R = Rz(z) @ Rx(x) @ Ry(y)`` (intrinsic rotations in the channel order). The order is a
  three-letter string such as ``"ZXY"``; angles are given in that same order.

Every function accepts arrays of shape ``(..., k)`` and returns ``(..., m)`` with the same leading
dimensions; inputs are converted to float64.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = [
    "EULER_ORDERS",
    "normalize",
    "quat_normalize",
    "quat_to_matrix",
    "matrix_to_quat",
    "rotation_6d_to_matrix",
    "matrix_to_rotation_6d",
    "euler_to_matrix",
    "matrix_to_euler",
    "quat_multiply",
    "quat_conjugate",
    "quat_apply",
    "quat_power",
    "quat_continuity",
    "axis_angle_to_matrix",
    "shortest_arc_quat",
    "shortest_arc_matrix",
    "frame_from_two_vectors",
    "any_perpendicular",
]

#: The six Tait–Bryan orders a BVH file may declare.
EULER_ORDERS: tuple[str, ...] = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")

_EPS = 1e-12


def _f64(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _check_last(name: str, x: np.ndarray, shape: tuple[int, ...]) -> None:
    if x.shape[x.ndim - len(shape) :] != shape or x.ndim < len(shape):
        raise ValueError(f"Invalid {name} shape {x.shape}; expected (..., {', '.join(map(str, shape))}).")


def normalize(v: np.ndarray, eps: float = _EPS) -> np.ndarray:
    """Unit vectors along the last axis; zero vectors stay zero.

    Args:
        v: ``(..., n)``.

    Returns:
        ``(..., n)`` float64.
    """
    v = _f64(v)
    if v.shape[-1] == 3:
        x, y, z = v[..., 0], v[..., 1], v[..., 2]
        n = np.sqrt(x * x + y * y + z * z)[..., None]
    else:
        n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    return v / np.maximum(n, eps)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` -> ``(..., 4)``."""
    q = _f64(q)
    _check_last("quaternion", q, (4,))
    return normalize(q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` (w, x, y, z) -> rotation matrices ``(..., 3, 3)``.

    The quaternion is normalised first, so any non-zero quaternion gives a proper rotation.
    """
    q = quat_normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        [
            1 - 2 * (yy + zz),
            2 * (xy - wz),
            2 * (xz + wy),
            2 * (xy + wz),
            1 - 2 * (xx + zz),
            2 * (yz - wx),
            2 * (xz - wy),
            2 * (yz + wx),
            1 - 2 * (xx + yy),
        ],
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> unit quaternions ``(..., 4)`` (w, x, y, z), ``w >= 0``.

    Uses the direct formula where ``w`` is large and, elsewhere, the numerically best of the four
    classical formulas (the one with the largest diagonal term), so rotations by pi are exact.
    """
    m = _f64(m)
    _check_last("rotation matrix", m, (3, 3))
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # fast path, exact whenever w is not small (trace > -0.5 means w > 0.35)
    w = 0.5 * np.sqrt(np.maximum(1.0 + trace, 0.0))
    inv = 0.25 / np.maximum(w, 1e-300)
    q = np.stack(
        [
            w,
            (m[..., 2, 1] - m[..., 1, 2]) * inv,
            (m[..., 0, 2] - m[..., 2, 0]) * inv,
            (m[..., 1, 0] - m[..., 0, 1]) * inv,
        ],
        axis=-1,
    )
    slow = trace <= -0.5
    if np.any(slow):
        q[slow] = _matrix_to_quat_robust(m[slow])
    return normalize(q)


def _matrix_to_quat_robust(m: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(n, 3, 3)`` -> quaternions ``(n, 4)``, ``w >= 0``, any rotation (pi included)."""
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # 4|w|^2, 4|x|^2, 4|y|^2, 4|z|^2
    diag = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1)
    best = np.argmax(diag, axis=-1)
    # candidate k (unnormalised, 4 * q * q_k) has component k equal to diag_k, the others from
    # off-diagonal sums and differences; pick each component from the best candidate
    a, b, c = m21 - m12, m02 - m20, m10 - m01  # 4 w x, 4 w y, 4 w z
    d, e, f = m10 + m01, m02 + m20, m21 + m12  # 4 x y, 4 x z, 4 y z
    q = np.stack(
        [
            np.choose(best, [diag[..., 0], a, b, c]),
            np.choose(best, [a, diag[..., 1], d, e]),
            np.choose(best, [b, d, diag[..., 2], f]),
            np.choose(best, [c, e, f, diag[..., 3]]),
        ],
        axis=-1,
    )
    q = normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def _rescale(v: np.ndarray) -> np.ndarray:
    """Divide each vector ``(..., 3)`` by its largest absolute component (zero vectors stay zero).

    Gram–Schmidt does not depend on the columns' lengths, and this keeps tiny (or huge) inputs away
    from the ``eps`` floor of :func:`normalize`.
    """
    scale = np.max(np.abs(v), axis=-1, keepdims=True)
    return v / np.where(scale > 0, scale, 1.0)


def rotation_6d_to_matrix(d6: np.ndarray) -> np.ndarray:
    """6D (first two columns of R) ``(..., 6)`` -> rotation matrices ``(..., 3, 3)`` by Gram–Schmidt.

    ``d6[..., 0:3]`` is the first column and ``d6[..., 3:6]`` the second. Degenerate input (a zero or
    parallel pair) still gives an orthonormal matrix with determinant +1.
    """
    d6 = _f64(d6)
    _check_last("6D rotation", d6, (6,))
    a1, a2 = _rescale(d6[..., 0:3]), _rescale(d6[..., 3:6])
    b1 = normalize(a1)
    b1 = np.where(np.linalg.norm(b1, axis=-1, keepdims=True) < 0.5, np.array([1.0, 0.0, 0.0]), b1)
    b2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    small = np.linalg.norm(b2, axis=-1, keepdims=True) < 1e-9 * np.maximum(
        np.linalg.norm(a2, axis=-1, keepdims=True), 1.0
    )
    b2 = np.where(small, any_perpendicular(b1), normalize(b2))
    # second Gram–Schmidt pass: nearly parallel columns leave rounding error after the first
    b2 = normalize(b2 - np.sum(b1 * b2, axis=-1, keepdims=True) * b1)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def matrix_to_rotation_6d(m: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> 6D ``(..., 6)``: the first two columns concatenated."""
    m = _f64(m)
    _check_last("rotation matrix", m, (3, 3))
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def _check_order(order: str) -> str:
    o = str(order).upper()
    if o not in EULER_ORDERS:
        raise ValueError(f"Invalid Euler order {order!r}; expected one of {', '.join(EULER_ORDERS)}.")
    return o


def euler_to_matrix(angles: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Euler angles ``(..., 3)`` in BVH channel order -> rotation matrices ``(..., 3, 3)``.

    Args:
        angles: ``(..., 3)``; ``angles[..., i]`` is the rotation about axis ``order[i]``.
        order: channel order such as ``"ZXY"``; ``R = R_order[0] @ R_order[1] @ R_order[2]``.
        degrees: angles in degrees (as BVH files store them) instead of radians.
    """
    angles = _f64(angles)
    _check_last("Euler angles", angles, (3,))
    o = _check_order(order)
    flat = angles.reshape(-1, 3)
    if flat.shape[0] == 0:
        return np.zeros(angles.shape[:-1] + (3, 3))
    from scipy.spatial.transform import Rotation  # noqa: PLC0415 - scipy.spatial takes 0.25 s to import

    # scipy: upper-case = intrinsic, R = R1 @ R2 @ R3, exactly BVH's meaning
    mats = Rotation.from_euler(o, flat, degrees=degrees).as_matrix()
    return mats.reshape(angles.shape[:-1] + (3, 3))


def matrix_to_euler(m: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> Euler angles ``(..., 3)`` in BVH channel order.

    The first and last angles lie in ``(-pi, pi]``, the middle one in ``[-pi/2, pi/2]``. At gimbal
    lock (middle angle at +-pi/2) the split between the first and last angle is arbitrary but the
    angles still reproduce ``m``.

    Args:
        m: ``(..., 3, 3)`` rotation matrices.
        order: channel order such as ``"ZXY"``.
        degrees: return degrees instead of radians.
    """
    m = _f64(m)
    _check_last("rotation matrix", m, (3, 3))
    o = _check_order(order)
    flat = m.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return np.zeros(m.shape[:-2] + (3,))
    from scipy.spatial.transform import Rotation  # noqa: PLC0415 - scipy.spatial takes 0.25 s to import

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock notice
        ang = Rotation.from_matrix(flat).as_euler(o, degrees=degrees)
    return ang.reshape(m.shape[:-2] + (3,))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` ``(..., 4)`` (broadcast); as matrices, ``R(a) @ R(b)``."""
    a, b = _f64(a), _f64(b)
    _check_last("quaternion", a, (4,))
    _check_last("quaternion", b, (4,))
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)``: the inverse of a unit quaternion. ``(..., 4)``."""
    q = _f64(q)
    _check_last("quaternion", q, (4,))
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_apply(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` ``(..., 3)`` by unit quaternions ``q`` ``(..., 4)`` (broadcast)."""
    q, v = _f64(q), _f64(v)
    _check_last("quaternion", q, (4,))
    _check_last("vector", v, (3,))
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_power(q: np.ndarray, f: np.ndarray | float) -> np.ndarray:
    """``q`` raised to the power ``f`` (the rotation about the same axis by ``f`` times the angle).

    ``q`` is first put on the shortest path (``w >= 0``), so ``f = 0.5`` is half the rotation.
    This is slerp from the identity to ``q`` at fraction ``f``.

    Args:
        q: ``(..., 4)`` unit quaternions.
        f: fraction, a float or an array broadcasting with ``q[..., 0]``.
    """
    q = quat_normalize(q)
    q = np.where(q[..., :1] < 0, -q, q)
    f = _f64(f)
    w = np.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    half = np.arctan2(s, w)  # theta / 2 in [0, pi/2]
    new_half = f * half
    # sin(f*h)/sin(h) -> f as h -> 0
    ratio = np.where(s > 1e-12, np.sin(new_half) / np.maximum(s, 1e-300), f)
    return np.concatenate([np.cos(new_half)[..., None], v * ratio[..., None]], axis=-1)


def quat_continuity(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so that ``dot(q_t, q_{t-1}) >= 0`` for every ``t``.

    Args:
        q: ``(..., T, ..., 4)`` quaternions; ``axis`` indexes time (not the last axis).

    Returns:
        The same rotations with continuous signs; the first frame is unchanged.
    """
    q = _f64(q)
    _check_last("quaternion", q, (4,))
    axis = axis % q.ndim
    if axis == q.ndim - 1:
        raise ValueError("quat_continuity: the time axis cannot be the quaternion axis")
    qt = np.moveaxis(q, axis, 0)
    if qt.shape[0] < 2:
        return q.copy()
    dots = np.sum(qt[1:] * qt[:-1], axis=-1)  # (T-1, ...)
    flips = np.where(dots < 0, -1.0, 1.0)
    signs = np.concatenate([np.ones_like(flips[:1]), np.cumprod(flips, axis=0)], axis=0)
    return np.moveaxis(qt * signs[..., None], 0, axis)


def axis_angle_to_matrix(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Rotation about unit ``axis`` ``(..., 3)`` by ``angle`` (radians, broadcast) -> ``(..., 3, 3)``."""
    k = normalize(axis)
    angle = _f64(angle)
    c = np.cos(angle)[..., None, None]
    s = np.sin(angle)[..., None, None]
    x, y, z = np.moveaxis(k, -1, 0)
    zero = np.zeros_like(x)
    kx = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(k.shape[:-1] + (3, 3))
    # Rodrigues: R = c I + s [k]x + (1 - c) k k^T
    return c * np.eye(3) + s * kx + (1 - c) * (k[..., :, None] * k[..., None, :])


def any_perpendicular(v: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each ``v`` ``(..., 3)`` (stable choice: the least aligned axis)."""
    v = normalize(v)
    a = np.abs(v)
    idx = np.argmin(a, axis=-1)
    e = np.eye(3)[idx]
    return normalize(np.cross(v, e))


def shortest_arc_quat(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``u`` to direction ``v`` ``(..., 3)`` -> ``(..., 4)``.

    Opposite vectors give a rotation by pi about an axis perpendicular to ``u``.
    """
    u, v = normalize(u), normalize(v)
    d = np.sum(u * v, axis=-1)
    c = np.cross(u, v)
    q = np.concatenate([(1.0 + d)[..., None], c], axis=-1)
    opposite = (1.0 + d) < 1e-10
    if np.any(opposite):
        q_pi = np.concatenate([np.zeros(d.shape + (1,)), any_perpendicular(u)], axis=-1)
        q = np.where(opposite[..., None], q_pi, q)
    return normalize(q)


def shortest_arc_matrix(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``u`` to ``v`` ``(..., 3)``, as ``(..., 3, 3)``.

    Computed without trigonometry: ``R = d I + [c]x + c c^T / (1 + d)`` with ``c = u x v``,
    ``d = u . v``; opposite vectors give a rotation by pi about an axis perpendicular to ``u``.
    """
    u, v = normalize(u), normalize(v)
    d = np.sum(u * v, axis=-1)
    c = np.cross(u, v)
    x, y, z = np.moveaxis(c, -1, 0)
    zero = np.zeros_like(x)
    cx = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(c.shape[:-1] + (3, 3))
    opposite = (1.0 + d) < 1e-8
    k = 1.0 / np.where(opposite, 1.0, 1.0 + d)
    # [c]x^2 = c c^T - |c|^2 I and |c|^2 = 1 - d^2, so R = d I + [c]x + c c^T / (1 + d)
    r = d[..., None, None] * np.eye(3) + cx + (c[..., :, None] * c[..., None, :]) * k[..., None, None]
    if np.any(opposite):
        p = any_perpendicular(u)
        r_pi = 2.0 * p[..., :, None] * p[..., None, :] - np.eye(3)
        r = np.where(opposite[..., None, None], r_pi, r)
    return r


def frame_from_two_vectors(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Right-handed orthonormal frame ``(..., 3, 3)`` from two directions ``(..., 3)``.

    Column 0 is ``primary`` normalised; column 1 is the part of ``secondary`` perpendicular to it,
    normalised; column 2 is their cross product. ``F_target @ F_rest.T`` is then the rotation that
    aims a rest primary direction exactly at the target one and turns the rest secondary into the
    target's plane. When ``secondary`` is parallel to ``primary`` a stable perpendicular is used.
    """
    a = normalize(primary)
    s = _f64(secondary)
    b = s - np.sum(a * s, axis=-1, keepdims=True) * a
    bn = np.linalg.norm(b, axis=-1, keepdims=True)
    b = np.where(bn < 1e-9, any_perpendicular(a), b / np.maximum(bn, 1e-300))
    c = np.cross(a, b)
    return np.stack([a, b, c], axis=-1)
