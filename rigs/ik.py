"""Analytic IK: canonical 3D joints ``(T, 15, 3)`` -> an :class:`~mocanet_anim.types.Animation` of a rig.

Vectorised over frames (the only Python loop is over bones). Frames and units: world frame,
right-handed, Y up, metres, the character faces +Z at rest; matrices act on column vectors;
quaternions are (w, x, y, z).

How a pose is solved (see ``rigs/README.md`` for the rig file that drives it):

1. The input is scaled by ``leg_length(rig) / leg_length(input)`` (hip-knee-ankle, both legs) so
   that its legs are as long as the rig's; the root path (horizontal and vertical) is scaled by the
   same factor, so a stride covers the ground the rig's legs cover. The rig keeps its own bone
   lengths; only directions are taken from the input.
2. Bones are visited parents first. Each bone gets a *world delta* ``D_b``, the rotation applied on
   top of its rest world orientation (world rotation ``G_b = D_b · Q_b``, ``Q_b`` the rest world
   rotation). An undriven bone inherits its parent's delta, so it keeps its rest rotation relative
   to its parent (fingers, toes, feet, end joints).
3. A driven chain (``[[drive]]``) aims the rig's rest direction between two canonical joints
   (``aim = [A, B]``) exactly at the input's A->B direction. The twist about that direction comes
   from a reference: the direction between two joints (``twist``: the spine for the pelvis, the
   shoulder line for the chest) or the normal of a limb's bending plane (``plane``). The fallback,
   used as a limb straightens, is the *swing from the parent* (the smallest rotation that carries
   the parent-posed rest direction onto the target). The twist angle is blended from the fallback
   to the reference with a smoothstep of the sine of the bend angle between ``sin 6°`` and
   ``sin 30°`` (a plane from a slightly bent limb is too noisy to trust: a few degrees of error in
   the forearm turn it by tens of degrees). While a limb is (nearly) straight its twist is *held* from the nearest frames
   where it was bent (interpolated in time between them), so a straight limb never flips and a
   limb that straightens and bends again keeps its twist; a hinge that looks bent backwards near
   straight (a hyperextended knee or elbow) is read as hyperextension, not as half a turn.
4. A chain of n bones (a spine) shares its rotation relative to the parent: bone k of n gets the
   fraction k/n of it (quaternion slerp from the identity). Because the partial rotations leave the
   end of a bent chain short of the target, the whole chain's rotation is corrected by two
   over-relaxed swings (shares kept equal), then the last bone is swung by the small remainder
   about its head so that joint B lands exactly on the target ray from A (a sphere-ray
   intersection). The same steps make aims exact when a bone's head is not at joint A (a neck bone
   above the shoulder line). Frames where the closed form does not apply keep iterating until the
   aim matches to 1e-7 rad.
5. Local rotations ``L_b = G_parent^T · G_b``, as quaternions whose signs are continuous in time.
6. Root translation: the rig's root bone is placed so that the rig's ``mid_hip`` site lands on the
   scaled input ``mid_hip``. For a rig whose root is the hips (mixamo's ``Hips``, smpl's ``pelvis``)
   that is the hip position; for a rig with a ground-level root bone (ue5_mannequin's ``root``) the
   root stays unrotated and carries the whole translation, so it follows the hips horizontally and
   stays near the ground (height 0) while the character stands at its rest height.
7. Standing on the floor (``ground=True``, the default; the floor is ``y = 0``): the clip is raised
   by one constant so that the planted ankle sits at the rig's rest ankle height
   (:meth:`Rig.rest_ankle_height`), and a foot whose toe joints would sink pitches up about the
   ankle just enough (:func:`_ground_offset`, :func:`_roll_feet`; ``rigs/README.md``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.kinematics import forward_kinematics
from mocanet_anim.rigs.loading import load_rig
from mocanet_anim.rigs.rig import Drive, Rig
from mocanet_anim.types import Animation, Joints3D

__all__ = ["solve", "forward_kinematics", "animation_joints", "leg_length", "SMOOTH_LO", "SMOOTH_HI"]

#: Below this sine of the bend angle a limb's twist is pure swing from the parent (about 6°).
SMOOTH_LO = 0.10
#: From this sine of the bend angle on (30°) the limb plane fixes the twist fully.
SMOOTH_HI = 0.50
_ANCHOR_W = 0.5  # blend weight from which a frame's own twist is kept and anchors the held twist
_AIM_TOL = 1e-7  # rad
_MAX_ITER = 60
_SHARED_STEPS = 2  # whole-chain correction steps before the last bone's closed-form polish
_ANKLES = (skeleton.R_ANKLE, skeleton.L_ANKLE)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip((x - SMOOTH_LO) / (SMOOTH_HI - SMOOTH_LO), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(_dot(a, a))


def _mv(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``m @ v`` for stacks of matrices ``(..., 3, 3)`` and vectors ``(..., 3)`` or ``(3,)``."""
    return np.einsum("...ij,...j->...i", m, v)


def _as_joints(joints: Joints3D | np.ndarray, fps: float | None) -> tuple[np.ndarray, float]:
    if isinstance(joints, Joints3D):
        x = np.asarray(joints.joints, dtype=np.float64)
        fps = joints.fps if fps is None else fps
    else:
        x = np.asarray(joints, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (skeleton.NUM_JOINTS, 3):
        raise InputError(f"IK input joints have shape {tuple(x.shape)}, expected (T, {skeleton.NUM_JOINTS}, 3)")
    if x.shape[0] == 0:
        raise InputError("IK input has no frames (T = 0); give at least one frame")
    if not np.all(np.isfinite(x)):
        raise InputError("IK input joints contain NaN or inf; fill or drop those frames first")
    fps = 30.0 if fps is None else float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise InputError(f"fps must be a positive number, got {fps}")
    return x, fps


def solve(
    joints: Joints3D | np.ndarray,
    rig: Rig | str,
    fps: float | None = None,
    *,
    ground: bool = True,
    contacts: np.ndarray | None = None,
) -> Animation:
    """Turn canonical 3D joints into local rotations and a root translation of ``rig``.

    Args:
        joints: a :class:`Joints3D`, or a ``(T, 15, 3)`` array in metres (world frame: Y up,
            facing +Z), canonical joint order.
        rig: a :class:`Rig` or a rig name/path for :func:`~mocanet_anim.rigs.load_rig`.
        fps: frames per second (default: the Joints3D's, or 30 for an array).
        ground: stand the rig on the floor ``y = 0`` (its planted ankles at the rig's own rest
            ankle height, no foot joint below the floor; step 7 of the module docstring). False
            leaves the mid-hip on the scaled input's and the feet at their rest rotation.
        contacts: ``(T, 2)`` bool, the right and left ankle planted (as
            :func:`mocanet_anim.motion.feet.detect_contacts` finds them); with ``ground``, the
            planted level is read from these frames (None: from the whole clip).

    Returns:
        An :class:`Animation` with ``rotations (T, B, 4)`` local (w, x, y, z), sign-continuous in
        time, and ``root_translation (T, 3)`` metres; ``meta`` holds ``rig``, ``scale`` (rig leg
        length / input leg length, the factor of the root path) and ``ground_offset`` (metres the
        root was raised to stand on the floor; 0 without ``ground``).

    Raises:
        InputError: wrong shape, no frames, non-finite values or a zero-height input.
    """
    rig = load_rig(rig) if not isinstance(rig, Rig) else rig
    x, fps = _as_joints(joints, fps)
    t = x.shape[0]
    in_height = skeleton.height(x)
    if not np.isfinite(in_height) or in_height < 1e-6:
        raise InputError("IK input has zero height (all joints at one point); give a real pose")
    in_leg = leg_length(x)
    scale = leg_length(rig.canonical_rest_joints()) / in_leg if in_leg > 1e-3 * in_height else rig.height / in_height
    xs = x * scale  # (T, 15, 3): the input's legs as long as the rig's

    h0, q0 = rig.rest_world()  # (B, 3), (B, 3, 3)
    j0 = rig.canonical_rest_joints()  # (15, 3)
    parents = rig.parents.tolist()
    nb = rig.num_bones
    eye = np.broadcast_to(np.eye(3), (t, 3, 3))
    delta: list[np.ndarray | None] = [None] * nb  # world deltas (T, 3, 3); inherited ones share arrays
    starts = {dr.bones[0]: dr for dr in rig.drives}
    final_heads: dict[int, np.ndarray] = {}  # heads whose ancestors are all solved

    def parent_delta(b: int) -> np.ndarray:
        p = parents[b]
        return eye if p < 0 else delta[p]  # type: ignore[return-value]

    for b in range(nb):
        if delta[b] is not None:
            continue  # set by its chain
        if b in starts:
            _solve_drive(starts[b], rig, xs, j0, h0, q0, delta, parent_delta(b), final_heads)
        else:
            delta[b] = parent_delta(b)

    # root translation: put the rig's mid_hip site on the scaled input's
    get = _delta_getter(delta, parents, {})
    heads: dict[int, np.ndarray] = {}
    mid = _site_position(rig, skeleton.MID_HIP, get, h0, q0, parents, heads, t, final_heads)
    root_translation = xs[:, skeleton.MID_HIP] - (mid - h0[0])
    offset = 0.0
    driven = list(rig.driven_bones)
    if ground:
        offset = _ground_offset(rig, get, h0, q0, parents, heads, root_translation, final_heads, contacts)
        root_translation[:, 1] += offset
        driven += _roll_feet(rig, delta, h0, q0, root_translation)

    # local rotations: only driven (and rolled) bones differ from their rest local rotation
    rotations = np.empty((t, nb, 4))
    rotations[:] = rig.rest_rotations
    ident = np.all(np.abs(q0 - np.eye(3)) < 1e-15, axis=(1, 2))  # rest world rotation is identity
    local = np.empty((t, len(driven), 4))
    for k, b in enumerate(driven):
        p = parents[b]
        g = delta[b] if ident[b] else delta[b] @ q0[b]  # world rotation (T, 3, 3)
        if p >= 0:
            gp = delta[p] if ident[p] else delta[p] @ q0[p]
            g = np.swapaxes(gp, -1, -2) @ g
        local[:, k] = rot.matrix_to_quat(g)
    rotations[:, driven] = rot.quat_continuity(local, axis=0)  # the others are constant

    return Animation(
        joint_names=rig.bone_names,
        parents=rig.parents.copy(),
        rest_translations=rig.offsets.copy(),
        rest_rotations=rig.rest_rotations.copy(),
        rotations=rotations,
        root_translation=root_translation,
        fps=fps,
        meta={"rig": rig.name, "scale": float(scale), "ground_offset": float(offset)},
    )


def leg_length(joints: np.ndarray) -> float:
    """Leg length of canonical joints ``(T, 15, 3)`` or ``(15, 3)``: hip-knee plus knee-ankle, the
    mean of both legs, the median over frames (the input's units)."""
    j = np.asarray(joints, dtype=np.float64).reshape(-1, skeleton.NUM_JOINTS, 3)
    total = 0.0
    for hip, knee, ankle in (
        (skeleton.R_HIP, skeleton.R_KNEE, skeleton.R_ANKLE),
        (skeleton.L_HIP, skeleton.L_KNEE, skeleton.L_ANKLE),
    ):
        total = total + _norm(j[:, knee] - j[:, hip]) + _norm(j[:, ankle] - j[:, knee])
    return float(np.median(total / 2.0))


def _ground_offset(rig: Rig, get, h0, q0, parents, heads, root: np.ndarray, final: dict, contacts=None) -> float:
    """How far to raise the root so that the planted ankles sit at the rig's rest ankle height.

    The planted level is the 10th percentile of the planted ankles' heights (``contacts``), or
    without contacts the 5th percentile over the clip of the lower ankle's height (so a few frames
    of noise do not decide it; a heel that lifts while the toes stay down does not either); the
    floor is ``y = 0``.
    """
    t = root.shape[0]
    lift = root[:, 1] - h0[0, 1]  # the root's head is at h0[0] in _head's frame
    ankles = np.stack(
        [_site_position(rig, j, get, h0, q0, parents, heads, t, final)[:, 1] + lift for j in _ANKLES], axis=1
    )  # (T, 2)
    if contacts is not None:
        c = np.asarray(contacts, dtype=bool)
        if c.shape != (t, 2):
            raise InputError(f"IK contacts have shape {tuple(c.shape)}, expected ({t}, 2): one flag per frame and foot")
        if c.any():
            return rig.rest_ankle_height() - float(np.percentile(ankles[c], 10))
    return rig.rest_ankle_height() - float(np.percentile(ankles.min(axis=1), 5))


def _roll_feet(rig: Rig, delta: list, h0: np.ndarray, q0: np.ndarray, root: np.ndarray) -> list[int]:
    """Pitch each foot up about its ankle where a toe joint would go below the floor; the rolled bones.

    Where a joint below the ankle would be lower than its rest height above the floor ``y = 0``, the
    foot turns about its horizontal side axis through the ankle by the smallest angle (up to 75°)
    that lifts those joints to it (to the ankle's own clearance when the ankle is lower than its
    rest height). The bones below the foot keep their rest rotation relative to it.
    """
    t = root.shape[0]
    parents = rig.parents.tolist()
    driven = set(rig.driven_bones)
    rest_h = rig.rest_heights()
    up = np.array([0.0, 1.0, 0.0])
    rolled: list[int] = []
    for chain in rig.feet():
        f, below = chain[0], list(chain[1:])
        if f in driven or not below:
            continue
        get = _delta_getter(delta, parents, {})
        heads: dict[int, np.ndarray] = {}
        lift = root - h0[0]
        pa = _head(f, get, h0, parents, heads, t) + lift  # (T, 3) the pivot
        v = np.stack([_head(b, get, h0, parents, heads, t) + lift - pa for b in below], axis=1)  # (T, n, 3)
        fwd = v.sum(axis=1) * np.array([1.0, 0.0, 1.0])
        flat = _dot(fwd, fwd) < 1e-12
        if np.any(flat):
            fwd[flat] = (_mv(delta[f][flat], np.array([0.0, 0.0, 1.0]))) * np.array([1.0, 0.0, 1.0])
        side = rot.normalize(np.cross(fwd, up))  # (T, 3): turning about it by a positive angle lifts the toes
        goal = rest_h[below][None, :] + np.minimum(pa[:, 1] - rest_h[f], 0.0)[:, None] - pa[:, 1:2]  # (T, n)
        a = v[..., 1]
        b = np.cross(side[:, None, :], v)[..., 1]
        rho = np.hypot(a, b)
        phi = np.arctan2(b, a)
        alpha = np.arccos(np.clip(goal / np.maximum(rho, 1e-12), -1.0, 1.0))
        need = np.where(a < goal, np.clip(phi - alpha, 0.0, None), 0.0)
        theta = np.minimum(need.max(axis=1), np.radians(75.0))  # (T,)
        if not np.any(theta > 0):
            continue
        delta[f] = rot.axis_angle_to_matrix(side, theta) @ delta[f]
        for k in below:
            if k not in driven:
                delta[k] = delta[parents[k]]
        rolled.append(f)
    return rolled


def _delta_getter(delta: list, parents: list[int], chain: dict[int, np.ndarray]) -> Callable[[int], np.ndarray]:
    def get(b: int) -> np.ndarray:
        while True:
            if b in chain:
                return chain[b]
            if delta[b] is not None:
                return delta[b]
            b = parents[b]  # not solved yet: it will inherit unless driven later

    get.solved = lambda b: b not in chain and delta[b] is not None  # type: ignore[attr-defined]
    return get


def _head(b: int, get, h0, parents, heads: dict[int, np.ndarray], t: int, final: dict | None = None) -> np.ndarray:
    """World head position of bone ``b`` (the root's head at its rest position), ``(T, 3)``.

    ``heads`` caches one evaluation; ``final`` caches, across drives, heads whose parent is solved
    for good (parents are solved before children, so its ancestors are too).
    """
    if b in heads:
        return heads[b]
    if final is not None and b in final:
        return final[b]
    p = parents[b]
    if p < 0:
        out = np.broadcast_to(h0[b], (t, 3))
    else:
        out = _head(p, get, h0, parents, heads, t, final) + _mv(get(p), h0[b] - h0[p])
    heads[b] = out
    if final is not None and (p < 0 or get.solved(p)):
        final[b] = out
    return out


def _site_position(rig: Rig, j: int, get, h0, q0, parents, heads, t: int, final: dict | None = None) -> np.ndarray:
    site = rig.sites[j]
    acc = np.zeros((t, 3))
    for b, p in zip(site.bones, site.points):
        acc = acc + _head(b, get, h0, parents, heads, t, final)
        if np.any(p != 0):
            acc = acc + _mv(get(b), q0[b] @ p)
    return acc / len(site.bones)


def _solve_drive(
    dr: Drive,
    rig: Rig,
    xs: np.ndarray,
    j0: np.ndarray,
    h0: np.ndarray,
    q0: np.ndarray,
    delta: list,
    dp: np.ndarray,
    final: dict,
) -> None:
    """World deltas of one driven chain, written into ``delta``."""
    t = xs.shape[0]
    ja, jb = dr.aim
    a0 = j0[jb] - j0[ja]
    a = xs[:, jb] - xs[:, ja]  # (T, 3)
    a0p = _mv(dp, a0)  # the rest aim carried by the parent
    short = _dot(a, a) < 1e-18
    if np.any(short):
        a = np.where(short[:, None], a0p, a)
    an = rot.normalize(a)
    dfb = rot.shortest_arc_matrix(a0p, an) @ dp  # swing from the parent, (T, 3, 3)

    ref = ref0 = None
    if dr.twist is not None:
        ref = xs[:, dr.twist[1]] - xs[:, dr.twist[0]]
        ref0 = j0[dr.twist[1]] - j0[dr.twist[0]]
        sine = _norm(np.cross(an, rot.normalize(ref)))
    elif dr.plane is not None:
        pa, pb, pc = dr.plane
        u1 = xs[:, pb] - xs[:, pa]
        u2 = xs[:, pc] - xs[:, pb]
        ref = np.cross(u1, u2)
        ref0 = np.cross(j0[pb] - j0[pa], dr.bend)
        denom = np.sqrt(_dot(u1, u1) * _dot(u2, u2))
        sine = _norm(ref) / np.maximum(denom, 1e-12)
    if ref is not None:
        # twist about the aim from the fallback's reference to the target's, blended by the bend
        u = _mv(dfb, ref0)
        u = rot.normalize(u - _dot(u, an)[:, None] * an)
        v = rot.normalize(ref - _dot(ref, an)[:, None] * an)
        theta = np.arctan2(_dot(an, np.cross(u, v)), _dot(u, v))  # (T,) in (-pi, pi]
        w = _smoothstep(sine)
        w = np.where(_dot(v, v) < 0.25, 0.0, w)  # reference undefined this frame
        theta = _held_twist(theta, w, dr.plane is not None)
        dt = rot.axis_angle_to_matrix(an, theta) @ dfb
    else:
        dt = dfb

    if _is_rigid_aim(rig, dr):
        delta[dr.bones[0]] = dt  # A and B ride on this bone's frame: the aim is exact already
        return
    # the chain's rotation relative to its parent (world frame), as a quaternion
    eq = rot.matrix_to_quat(dt @ np.swapaxes(dp, -1, -2))
    parents = rig.parents.tolist()
    # a few over-relaxed swings of the whole chain (shares kept equal) bring B close to the ray...
    chain, eq = _refine_chain(rig, dr, eq, dp, dt, an, a0p, delta, final, h0, q0, max_iter=_SHARED_STEPS)
    last = dr.bones[-1]
    # ...then a small swing of the last bone about its head puts B (rigid in its frame) exactly on
    # the target ray A + s * an, at the intersection nearest to where B is now
    get = _delta_getter(delta, parents, chain)
    heads: dict[int, np.ndarray] = {}
    pa_ = _site_position(rig, ja, get, h0, q0, parents, heads, t, final)
    pb_ = _site_position(rig, jb, get, h0, q0, parents, heads, t, final)
    hn = _head(last, get, h0, parents, heads, t, final)
    w_ = pb_ - hn  # B relative to the last bone's head, (T, 3)
    d_ = hn - pa_
    proj = _dot(an, d_)
    disc = proj * proj - (_dot(d_, d_) - _dot(w_, w_))
    root = np.sqrt(np.maximum(disc, 0.0))
    now = _dot(an, pb_ - pa_)
    lam = np.where(np.abs(proj + root - now) <= np.abs(proj - root - now), proj + root, proj - root)
    target = pa_ + lam[:, None] * an
    polished = dict(chain)
    polished[last] = rot.shortest_arc_matrix(w_, target - hn) @ chain[last]
    bad = (lam <= 0) | (disc < 0)
    if not _rides_on(rig, jb, last):
        got = rot.normalize(
            _site_position(rig, jb, _delta_getter(delta, parents, polished), h0, q0, parents, {}, t, final) - pa_
        )
        bad |= np.arccos(np.clip(_dot(got, an), -1.0, 1.0)) >= _AIM_TOL
    chain = polished
    idx = np.flatnonzero(bad)
    if idx.size:
        # B not rigid with the last bone, or the ray misses B's sphere: iterate on those frames
        sub_delta = [None if d is None else d[idx] for d in delta]
        sub_final = {k: v[idx] for k, v in final.items()}
        sub, _ = _refine_chain(rig, dr, eq[idx], dp[idx], None, an[idx], a0p[idx], sub_delta, sub_final, h0, q0, 1)
        for b, m in sub.items():
            chain[b] = chain[b].copy()
            chain[b][idx] = m
    for b, m in chain.items():
        delta[b] = m


def _refine_chain(
    rig: Rig,
    dr: Drive,
    eq: np.ndarray,
    dp: np.ndarray,
    dt: np.ndarray | None,
    an: np.ndarray,
    a0p: np.ndarray,
    delta: list,
    final: dict,
    h0: np.ndarray,
    q0: np.ndarray,
    depth: int = 0,
    max_iter: int = _MAX_ITER,
) -> tuple[dict[int, np.ndarray], np.ndarray]:
    """World deltas of a chain whose rig A->B direction matches ``an`` to ``_AIM_TOL``.

    Starts from the chain rotation ``eq`` ``(T, 4)`` and corrects it by over-relaxed swings: a
    shared chain (or an off-pivot bone) turns its A->B direction by only a fraction ``g`` of its
    own rotation, so each correction is scaled by ``1 / g`` (the rest gain first, then the gain
    measured per frame between iterations, a secant step). Frames that have converged drop out.

    Returns:
        The chain's world deltas and its final rotation ``eq`` (after ``max_iter`` steps at most).
    """
    t = eq.shape[0]
    ja, jb = dr.aim
    parents = rig.parents.tolist()
    g = np.full(t, _chain_gain(rig, dr, h0, q0))
    prev_got = prev_step = None
    chain: dict[int, np.ndarray] = {}
    for it in range(max_iter + 1):
        chain = _chain_deltas(dr, eq, dp, dt if it == 0 else None)
        get = _delta_getter(delta, parents, chain)
        heads: dict[int, np.ndarray] = {}
        pa_ = _site_position(rig, ja, get, h0, q0, parents, heads, t, final)
        pb_ = _site_position(rig, jb, get, h0, q0, parents, heads, t, final)
        got = rot.normalize(pb_ - pa_)
        err = np.arccos(np.clip(_dot(got, an), -1.0, 1.0))
        bad = err >= _AIM_TOL
        if not bad.any() or it == max_iter:
            break
        if prev_got is not None:
            moved = np.arccos(np.clip(_dot(got, prev_got), -1.0, 1.0))
            g = np.where(prev_step > 1e-9, np.clip(moved / np.maximum(prev_step, 1e-300), 0.1, 1.0), g)
        corr = rot.shortest_arc_quat(got, an)
        step = err / g  # the chain rotation applied this time
        eq = rot.quat_multiply(rot.quat_power(corr, 1.0 / g), eq)
        prev_got, prev_step = got, step
        if it >= 1 and depth == 0 and bad.mean() < 0.25:
            # most frames are done: finish the rest on the subset of frames that are not
            idx = np.flatnonzero(bad)
            sub_delta = [None if d is None else d[idx] for d in delta]
            sub_final = {k: v[idx] for k, v in final.items()}
            sub, sub_eq = _refine_chain(
                rig, dr, eq[idx], dp[idx], None, an[idx], a0p[idx], sub_delta, sub_final, h0, q0, 1
            )
            chain = _chain_deltas(dr, eq, dp)
            eq = eq.copy()
            eq[idx] = sub_eq
            for b, m in sub.items():
                m_full = chain[b].copy()
                m_full[idx] = m
                chain[b] = m_full
            return chain, eq
    return chain, eq


def _held_twist(theta: np.ndarray, w: np.ndarray, unoriented: bool) -> np.ndarray:
    """Twist angles ``(T,)`` about the aim, relative to the swing-from-parent fallback.

    Frames where the reference is defined well enough (``w >= 0.5``, a bend of about 17° or more)
    keep their twist. Elsewhere the twist is *held*: interpolated in time between the nearest such
    frames (their value at the ends of the clip, zero when there is none), and the frame's own
    measurement is blended in with weight ``w``. For a limb plane the normal's sign is ambiguous
    near straight (a hyperextended knee or elbow bends "backwards"), so the measurement is taken
    modulo pi, nearest to the held twist. The result is continuous while a limb straightens and bends again.
    """
    t = theta.shape[0]
    sure = w >= _ANCHOR_W
    idx = np.flatnonzero(sure)
    held = np.interp(np.arange(t), idx, np.unwrap(theta[idx])) if idx.size else np.zeros(t)
    period = np.pi if unoriented else 2 * np.pi
    diff = (theta - held + period / 2) % period - period / 2
    return np.where(sure, held, held + w * diff)


def _chain_deltas(dr: Drive, eq: np.ndarray, dp: np.ndarray, full: np.ndarray | None = None) -> dict[int, np.ndarray]:
    """World deltas of a chain: bone k of n gets the fraction k/n of rotation ``eq`` on top of ``dp``.

    Args:
        eq: ``(T, 4)`` the chain's rotation relative to its parent (world frame).
        dp: ``(T, 3, 3)`` the parent's world delta.
        full: ``R(eq) @ dp`` if already known (the last bone's delta).
    """
    n = len(dr.bones)
    out = {}
    for k, b in enumerate(dr.bones[:-1]):
        out[b] = rot.quat_to_matrix(rot.quat_power(eq, (k + 1) / n)) @ dp
    out[dr.bones[-1]] = full if full is not None else rot.quat_to_matrix(eq) @ dp
    return out


def _rides_on(rig: Rig, j: int, b: int) -> bool:
    """True when canonical joint ``j`` is fixed in bone ``b``'s frame.

    That is: every point of its site is on ``b`` (its head included), or on a descendant of ``b``
    reached through bones that IK does not drive (they keep their rest pose relative to ``b``).
    """
    driven = set(rig.driven_bones)
    parents = rig.parents.tolist()
    for s, p in zip(rig.sites[j].bones, rig.sites[j].points):
        if s == b:
            continue  # b's head or a point in b's frame
        # the point moves with s's frame if it is off the head, else with s's parent's
        k = s if np.any(p) else parents[s]
        while k != b:
            if k < 0 or k in driven:
                return False
            k = parents[k]
    return True


def _is_rigid_aim(rig: Rig, dr: Drive) -> bool:
    """True when a single bone carries both aim joints rigidly (then ``B - A = D_b (B0 - A0)``)."""
    return len(dr.bones) == 1 and all(_rides_on(rig, j, dr.bones[0]) for j in dr.aim)


def _chain_gain(rig: Rig, dr: Drive, h0: np.ndarray, q0: np.ndarray) -> float:
    """How far the rig's A->B direction turns per radian of chain rotation, at rest (largest over axes).

    1 for a single bone whose head is at joint A; less for a shared chain or an off-pivot bone.
    """
    key = f"gain:{dr.bones}"
    if key in rig._cache:
        return rig._cache[key]
    j0 = rig.canonical_rest_joints()
    ja, jb = dr.aim
    a0 = rot.normalize(j0[jb] - j0[ja])
    eps = 1e-4
    perp1 = rot.any_perpendicular(a0)
    axes = np.stack([perp1, np.cross(a0, perp1)])  # (2, 3)
    eq = rot.matrix_to_quat(rot.axis_angle_to_matrix(axes, eps))  # (2, 4)
    ident = np.broadcast_to(np.eye(3), (2, 3, 3))
    chain = _chain_deltas(dr, eq, ident)
    delta = [None] * rig.num_bones
    parents = rig.parents.tolist()
    for b in range(rig.num_bones):
        if b < dr.bones[0]:
            delta[b] = ident
    get = _delta_getter(delta, parents, chain)
    heads: dict[int, np.ndarray] = {}
    v = _site_position(rig, jb, get, h0, q0, parents, heads, 2) - _site_position(
        rig, ja, get, h0, q0, parents, heads, 2
    )
    turned = np.arccos(np.clip(rot.normalize(v) @ a0, -1.0, 1.0))
    gain = float(np.clip(turned.max() / eps, 0.2, 1.0))
    rig._cache[key] = gain
    return gain


def animation_joints(anim: Animation, rig: Rig | str) -> np.ndarray:
    """The canonical joints where they sit on ``rig`` posed by ``anim``: ``(T, 15, 3)`` metres."""
    rig = load_rig(rig) if not isinstance(rig, Rig) else rig
    pos, world = forward_kinematics(anim)
    return rig.joints_from_pose(pos, world)
