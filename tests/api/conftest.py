"""Fixtures for the API tests: a Mixamo-style character asset and a shot stage built at test time.

They are shared with the format tests and defined in ``tests/_usd_stages.py``.
"""

from __future__ import annotations

from _usd_stages import build_asset, build_shot, clip, make_clip, make_shot, mixamo_animation, shot  # noqa: F401
