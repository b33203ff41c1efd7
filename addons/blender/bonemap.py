"""Match bones of two armatures by name (pure Python, no ``bpy``).

Names are reduced to a key before matching: a namespace prefix (``mixamorig:``, ``mixamorig1:``,
``Character1:`` ...) is dropped, then Unreal Engine 5 mannequin and SMPL names are translated to the
Mixamo name of the same body part (``upperarm_l`` and ``left_shoulder`` -> ``LeftArm``), and case is
ignored. Bones whose keys are equal are matched; a user map (``"their bone = imported bone"`` pairs)
overrides the automatic match.
"""

from __future__ import annotations

from collections.abc import Iterable

#: UE5 mannequin and SMPL bone names -> the Mixamo name of the same body part.
ALIASES: dict[str, str] = {}
_TABLE = {
    "Hips": ("pelvis",),
    "Spine": ("spine_01", "spine1"),
    "Spine1": ("spine_02", "spine2"),
    "Spine2": ("spine_03", "spine3"),
    "Neck": ("neck_01", "neck"),
    "Head": ("head",),
    "LeftShoulder": ("clavicle_l", "left_collar"),
    "LeftArm": ("upperarm_l", "left_shoulder"),
    "LeftForeArm": ("lowerarm_l", "left_elbow"),
    "LeftHand": ("hand_l", "left_wrist"),
    "RightShoulder": ("clavicle_r", "right_collar"),
    "RightArm": ("upperarm_r", "right_shoulder"),
    "RightForeArm": ("lowerarm_r", "right_elbow"),
    "RightHand": ("hand_r", "right_wrist"),
    "LeftUpLeg": ("thigh_l", "left_hip"),
    "LeftLeg": ("calf_l", "left_knee"),
    "LeftFoot": ("foot_l", "left_ankle"),
    "LeftToeBase": ("ball_l", "left_foot"),
    "RightUpLeg": ("thigh_r", "right_hip"),
    "RightLeg": ("calf_r", "right_knee"),
    "RightFoot": ("foot_r", "right_ankle"),
    "RightToeBase": ("ball_r", "right_foot"),
}
for _mixamo, _others in _TABLE.items():
    for _n in _others:
        ALIASES[_n.lower()] = _mixamo

#: rig names of ``mocanet-anim`` and a bone that only that naming has.
CONVENTIONS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("ue5_mannequin", ("spine_01", "upperarm_l", "thigh_l")),
    ("smpl", ("left_collar", "left_hip", "spine1")),
    ("mixamo", ("hips", "leftupleg", "leftarm")),
)


def strip_prefix(name: str) -> str:
    """The bone name without a namespace prefix (``mixamorig1:LeftArm`` -> ``LeftArm``)."""
    return name.rsplit(":", 1)[-1]


def key(name: str) -> str:
    """The matching key of a bone name (the lower-case Mixamo name of its body part where known)."""
    base = strip_prefix(name).strip()
    return ALIASES.get(base.lower(), base).lower()


def parse_user_map(text: str) -> dict[str, str]:
    """``"A = B, C = D"`` (commas, semicolons or new lines between pairs) -> ``{"A": "B", "C": "D"}``.

    Raises:
        ValueError: a pair without ``=``, naming the pair.
    """
    out: dict[str, str] = {}
    for raw in text.replace(";", "\n").replace(",", "\n").splitlines():
        pair = raw.strip()
        if not pair:
            continue
        if "=" not in pair:
            raise ValueError(f"bone map entry '{pair}' has no '=': write 'your bone = imported bone'")
        a, b = (s.strip() for s in pair.split("=", 1))
        if not a or not b:
            raise ValueError(f"bone map entry '{pair}' needs a bone name on both sides of '='")
        out[a] = b
    return out


def match_bones(
    target: Iterable[str], source: Iterable[str], user_map: dict[str, str] | None = None
) -> tuple[dict[str, str], list[str]]:
    """Match target bones to source bones.

    Args:
        target: bone names of the armature that receives the motion.
        source: bone names of the armature that carries it.
        user_map: target name -> source name, taking precedence over the automatic match.

    Returns:
        (target -> source for every matched bone, unmatched target bones in the given order).
    """
    source = list(source)
    src_names = set(source)
    by_key: dict[str, str] = {}
    for s in source:
        by_key.setdefault(key(s), s)
    mapping: dict[str, str] = {}
    unmapped: list[str] = []
    user_map = user_map or {}
    for t in target:
        if t in user_map and user_map[t] in src_names:
            mapping[t] = user_map[t]
        elif t in src_names:
            mapping[t] = t
        elif key(t) in by_key:
            mapping[t] = by_key[key(t)]
        else:
            unmapped.append(t)
    return mapping, unmapped


def detect_convention(names: Iterable[str]) -> str | None:
    """The ``mocanet-anim`` built-in rig whose naming these bones follow (None if none does)."""
    keys = {strip_prefix(n).lower() for n in names}
    for rig, marks in CONVENTIONS:
        if all(m in keys for m in marks):
            return rig
    return None
