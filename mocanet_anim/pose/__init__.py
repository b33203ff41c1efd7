"""Video → 2D pose track: streaming decode, MediaPipe BlazePose, 15-joint mapping, cleaning.

The main entry point is :func:`extract_track`; ``mocanet-anim extract`` is its command line.
"""

from mocanet_anim.pose.extract import ExtractOptions, ExtractReport, extract_track, write_preview
from mocanet_anim.pose.extract_people import extract_people, select_people

__all__ = ["ExtractOptions", "ExtractReport", "extract_people", "extract_track", "select_people", "write_preview"]
