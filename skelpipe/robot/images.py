"""Camera frames: decode ``Image`` / ``CompressedImage`` payloads to RGB, and the resize/crop plan.

An undecodable frame yields None (the caller drops and counts it); nothing is zero-filled.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Intrinsics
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


@dataclass(frozen=True)
class FramePlan:
    """How source frames become stored frames: optional centre crop, then optional resize.

    crop: (x0, y0, width, height) pixels of the source, or None. size: stored (width, height).
    """

    source_size: tuple[int, int]
    size: tuple[int, int]
    crop: tuple[int, int, int, int] | None = None

    @property
    def reduction(self) -> int:
        """Largest JPEG decode reduction (1, 2, 4, 8) that still leaves at least the stored size
        (and keeps the crop window on whole reduced pixels)."""
        x0, y0, cw, ch = self.crop or (0, 0, *self.source_size)
        best = 1
        for f in (2, 4, 8):
            if cw // f >= self.size[0] and ch // f >= self.size[1] and not (x0 % f or y0 % f or cw % f or ch % f):
                best = f
        return best

    def accepts(self, rgb: np.ndarray) -> bool:
        """Whether a decoded frame has the source size or the reduced size :meth:`apply` expects."""
        w, h = self.source_size
        f = self.reduction
        return (rgb.shape[1], rgb.shape[0]) in ((w, h), (-(-w // f), -(-h // f)))

    @staticmethod
    def make(width: int, height: int, resize: tuple[int, int, str] | None) -> "FramePlan":
        """resize: None, or (width, height, "stretch" | "crop")."""
        if resize is None:
            return FramePlan((width, height), (width, height))
        w, h, mode = resize
        if mode == "crop":
            scale = min(width / w, height / h)
            cw, ch = int(round(w * scale)), int(round(h * scale))
            x0, y0 = (width - cw) // 2, (height - ch) // 2
            return FramePlan((width, height), (w, h), (x0, y0, cw, ch))
        return FramePlan((width, height), (w, h))

    def intrinsics(self, source: Intrinsics) -> Intrinsics:
        """Intrinsics of the stored frames."""
        intr = source
        if self.crop is not None:
            intr = intr.cropped(*self.crop)
        if (intr.width, intr.height) != self.size:
            intr = intr.resized(*self.size)
        return intr

    def apply(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) source frame (full or :attr:`reduction`-reduced) -> stored frame (``self.size``)."""
        if self.crop is not None:
            f = 1 if rgb.shape[1] == self.source_size[0] else self.reduction
            x0, y0, cw, ch = (c // f for c in self.crop)
            rgb = rgb[y0:y0 + ch, x0:x0 + cw]
        if (rgb.shape[1], rgb.shape[0]) != self.size:
            rgb = cv2.resize(rgb, self.size, interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(rgb)

    def to_json(self) -> dict:
        return {"source_size": list(self.source_size), "size": list(self.size),
                "crop_xywh": list(self.crop) if self.crop else None,
                "kind": "crop+resize" if self.crop else ("resize" if self.size != self.source_size else "identity")}
