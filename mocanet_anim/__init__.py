"""mocanet-anim: turn an ordinary video of a person into a 3D animation on a named rig.

This package is importable without torch: the model is loaded only by the stages that need it.
"""

from mocanet_anim._version import __version__

__all__ = ["__version__"]
