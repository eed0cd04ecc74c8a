"""Process-level memory settings that keep per-frame work flat in clip length.

glibc raises its mmap threshold dynamically each time a large mmapped block is freed, so after
the first frame every per-frame image buffer (0.7 MB for 640x360 RGB: the decoded frame, the
estimator's copy) comes from the heap instead. The small arrays a stage keeps per frame
(detections, keypoints) then land between those buffers, the holes no longer fit the next frame,
and the heap grows by about one frame per frame (issue 12: lift-human 2.4 GB at 3,232 frames).
Pinning the threshold turns the dynamic adjustment off: large buffers are mmapped and returned
to the system when freed, and only the small retained state stays on the heap.
"""

from __future__ import annotations

import sys

#: Blocks at least this large (bytes) are mmapped, whatever was freed before (glibc's default start).
MMAP_THRESHOLD = 128 * 1024
_M_MMAP_THRESHOLD = -3  # mallopt parameter number in glibc's malloc.h
_pinned = False


def pin_malloc_mmap_threshold() -> bool:
    """Fix glibc's mmap threshold at :data:`MMAP_THRESHOLD` for this process (idempotent).
    Returns False where it does not apply (not Linux/glibc)."""
    global _pinned
    if _pinned:
        return True
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    _pinned = bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD))
    return _pinned
