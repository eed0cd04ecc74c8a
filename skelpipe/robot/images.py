"""Camera frames: decode ``Image`` / ``CompressedImage`` payloads to RGB, and how ``camera.resize``
becomes a :class:`~skelpipe.frame_transform.FrameTransform`.

An undecodable frame yields None (the caller drops and counts it); nothing is zero-filled.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..frame_transform import FrameTransform
from .bags import ImageMessage

_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3}


_REDUCED = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
            8: cv2.IMREAD_REDUCED_COLOR_8}


def decode_image(msg: ImageMessage, reduction: int = 1) -> np.ndarray | None:
    """-> (H, W, 3) uint8 RGB, or None if the payload is truncated, undecodable or unsupported.

    reduction: 2, 4 or 8 lets a JPEG decode straight to 1/reduction size (libjpeg's scaled IDCT,
    much cheaper than a full decode + resize); raw images and PNGs come back at full size.
    """
    if msg.compressed:
        buf = np.frombuffer(msg.data, dtype=np.uint8)
        if buf.size == 0:
            return None
        bgr = cv2.imdecode(buf, _REDUCED.get(reduction, cv2.IMREAD_COLOR))
        if bgr is None:
            return None
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    enc = msg.encoding.lower()
    ch = _CHANNELS.get(enc)
    if ch is None or msg.width <= 0 or msg.height <= 0:
        return None
    step = msg.step or msg.width * ch
    if step < msg.width * ch or len(msg.data) < step * msg.height:
        return None  # truncated payload
    rows = np.frombuffer(msg.data, dtype=np.uint8, count=step * msg.height).reshape(msg.height, step)
    img = rows[:, : msg.width * ch].reshape(msg.height, msg.width, ch)
    if enc in ("rgb8", "8uc3"):
        return np.ascontiguousarray(img)
    if enc == "bgr8":
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if enc == "rgba8":
        return cv2.cvtColor(img, cv2.COLOR_RGBA2RGB)
    if enc == "bgra8":
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)


def stored_frame_transform(width: int, height: int, resize: tuple[int, int, str] | None) -> FrameTransform:
    """Recorded (width, height) frames -> stored frames for ``camera.resize`` = None or
    (width, height, "stretch" | "crop")."""
    if resize is None:
        return FrameTransform.identity(width, height)
    w, h, mode = resize
    return FrameTransform.create("centre_crop" if mode == "crop" else "resize", width, height, w, h)
