"""The motion stages of ``export`` (torch-free: numpy, scipy, the ground and the rigs).

One module per stage, in the order :func:`mocanet_anim.pipeline.run_pipeline` calls them:

* :mod:`~mocanet_anim.motion.repairs` -- the model's camera-frame joints repaired: the pose
  estimator's 3D blended in (:func:`blend_pose3d`), depth flips undone (:func:`fix_depth_flips`),
  one length per bone (:func:`steady_limbs`).
* :mod:`~mocanet_anim.motion.world` -- the root path (:func:`root_trajectory`), the up axis, the
  ground and the facing (:func:`camera_to_world`), the ground under the planted feet
  (:func:`ground_on_contacts`), the root-motion modes
  (:func:`apply_root_motion_joints`).
* :mod:`~mocanet_anim.motion.feet` -- planted feet (:func:`detect_contacts`) held still
  (:func:`lock_feet`).
* :mod:`~mocanet_anim.motion.smoothing` -- :func:`smooth_joints`.
* :mod:`~mocanet_anim.motion.quality` -- the measures of the result (:func:`quality_report`).

Every stage is a plain function on ``(T, 15, 3)`` numpy arrays.
"""

from mocanet_anim.motion.feet import detect_contacts, lock_feet, two_bone
from mocanet_anim.motion.quality import (
    foot_skate_cm,
    limb_turn_2d,
    max_rotation_step,
    quality_report,
    rotation_jumps,
    rotation_steps,
)
from mocanet_anim.motion.repairs import blend_pose3d, bone_vectors, fix_depth_flips, from_bone_vectors, steady_limbs
from mocanet_anim.motion.smoothing import smooth_joints
from mocanet_anim.motion.world import (
    ROOT_MOTION_MODES,
    apply_root_motion_joints,
    camera_to_world,
    estimate_up,
    facing_yaw,
    ground_on_contacts,
    rig_ankle_height,
    root_trajectory,
)

__all__ = [
    "ROOT_MOTION_MODES",
    "apply_root_motion_joints",
    "blend_pose3d",
    "bone_vectors",
    "camera_to_world",
    "detect_contacts",
    "estimate_up",
    "facing_yaw",
    "fix_depth_flips",
    "foot_skate_cm",
    "from_bone_vectors",
    "ground_on_contacts",
    "limb_turn_2d",
    "lock_feet",
    "max_rotation_step",
    "quality_report",
    "rig_ankle_height",
    "root_trajectory",
    "rotation_jumps",
    "rotation_steps",
    "smooth_joints",
    "steady_limbs",
    "two_bone",
]
