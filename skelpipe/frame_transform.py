"""The one frame-transform geometry: a source frame -> a crop window -> a resize to the output.

Used where recorded robot frames become stored frames (``camera.resize``) and where stored frames
become overlays (``render-overlay --frame-transform``). The crop window
``(crop_x0, crop_y0, crop_width, crop_height)`` (source pixels) is resized to the output with the
half-pixel-centre convention of ``cv2.resize`` and :meth:`Intrinsics.resized`:
``x_out = (x - crop_x0 + 0.5) * width / crop_width - 0.5``. ``mode="resize"`` uses the whole
frame; ``mode="centre_crop"`` the largest centred window with the output's aspect ratio.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from .camera import Intrinsics

FRAME_TRANSFORM_MODES = ("resize", "centre_crop")
#: JPEG decode reductions libjpeg's scaled IDCT offers (see :attr:`FrameTransform.jpeg_reduction`).
JPEG_REDUCTIONS = (2, 4, 8)


@dataclass(frozen=True)
class FrameTransform:
    """Source frame (src_width x src_height px) -> output frame (width x height px)."""

    mode: str
    src_width: int
    src_height: int
    width: int
    height: int
    crop_x0: int
    crop_y0: int
    crop_width: int
    crop_height: int

    @staticmethod
    def create(mode: str, src_width: int, src_height: int, width: int, height: int) -> FrameTransform:
        """Build the transform for ``mode`` in FRAME_TRANSFORM_MODES; sizes in pixels."""
        if mode not in FRAME_TRANSFORM_MODES:
            raise ValueError(f"frame transform mode must be one of {FRAME_TRANSFORM_MODES}, got {mode!r}")
        if min(src_width, src_height, width, height) <= 0:
            raise ValueError("frame sizes must be positive")
        if mode == "resize":
            return FrameTransform(mode, src_width, src_height, width, height, 0, 0, src_width, src_height)
        if src_width * height > src_height * width:  # source is wider than the output
            crop_w, crop_h = min(src_width, round(src_height * width / height)), src_height
        else:
            crop_w, crop_h = src_width, min(src_height, round(src_width * height / width))
        return FrameTransform(mode, src_width, src_height, width, height,
                              (src_width - crop_w) // 2, (src_height - crop_h) // 2, crop_w, crop_h)

    @staticmethod
    def identity(width: int, height: int) -> FrameTransform:
        return FrameTransform.create("resize", width, height, width, height)

    # ---- sizes -----------------------------------------------------------------------------
    @property
    def source_size(self) -> tuple[int, int]:
        return (self.src_width, self.src_height)

    @property
    def size(self) -> tuple[int, int]:
        return (self.width, self.height)

    @property
    def crop_xywh(self) -> tuple[int, int, int, int]:
        return (self.crop_x0, self.crop_y0, self.crop_width, self.crop_height)

    @property
    def is_identity(self) -> bool:
        return self.crop_xywh + self.size == (0, 0) + self.source_size + self.source_size

    # ---- geometry --------------------------------------------------------------------------
    def pixels(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) source pixels -> (..., 2) float64 output pixels."""
        xy = np.asarray(xy, dtype=np.float64)
        sx, sy = self.width / self.crop_width, self.height / self.crop_height
        out = np.empty_like(xy)
        out[..., 0] = (xy[..., 0] - self.crop_x0 + 0.5) * sx - 0.5
        out[..., 1] = (xy[..., 1] - self.crop_y0 + 0.5) * sy - 0.5
        return out

    def keypoints(self, kp: np.ndarray) -> np.ndarray:
        """(..., 4) ``(u, v, d, valid)`` of the source frame -> (..., 4) float32 of the output frame.

        Depth and validity are unchanged; points falling outside the crop stay valid (out of
        frame); invalid points stay canonical zeros.
        """
        kp = np.asarray(kp, dtype=np.float64)
        xy = np.stack([kp[..., 0] * self.src_width, kp[..., 1] * self.src_height], axis=-1)
        xy = self.pixels(xy)
        out = kp.copy()
        valid = kp[..., 3] > 0.5
        out[..., 0] = np.where(valid, xy[..., 0] / self.width, 0.0)
        out[..., 1] = np.where(valid, xy[..., 1] / self.height, 0.0)
        return out.astype(np.float32)

    def intrinsics(self, intr: Intrinsics) -> Intrinsics:
        """Intrinsics of the source frame -> intrinsics of the output frame (a step that changes
        nothing is skipped, so an identity transform returns them exactly)."""
        if (intr.width, intr.height) != self.source_size:
            raise ValueError(f"intrinsics are for {intr.width}x{intr.height}, frames are "
                             f"{self.src_width}x{self.src_height}")
        out = intr.cropped(*self.crop_xywh) if self.mode == "centre_crop" else intr
        if (out.width, out.height) != self.size:
            out = out.resized(self.width, self.height)
        return out

    # ---- pixels ----------------------------------------------------------------------------
    @property
    def jpeg_reduction(self) -> int:
        """Largest JPEG decode reduction (1, 2, 4, 8) that still leaves at least the output size
        (and keeps the crop window on whole reduced pixels)."""
        x0, y0, cw, ch = self.crop_xywh
        best = 1
        for f in JPEG_REDUCTIONS:
            if cw // f >= self.width and ch // f >= self.height and not (x0 % f or y0 % f or cw % f or ch % f):
                best = f
        return best

    def accepts(self, rgb: np.ndarray) -> bool:
        """Whether a frame has the source size or the :attr:`jpeg_reduction`-reduced source size."""
        w, h = self.source_size
        f = self.jpeg_reduction
        return (rgb.shape[1], rgb.shape[0]) in ((w, h), (-(-w // f), -(-h // f)))

    def image(self, rgb: np.ndarray) -> np.ndarray:
        """(src_height, src_width, 3) uint8 (or the :attr:`jpeg_reduction`-reduced source) ->
        (height, width, 3) uint8, contiguous. Area averaging when shrinking, bilinear when enlarging."""
        if (rgb.shape[1], rgb.shape[0]) == self.source_size:
            f = 1
        elif self.jpeg_reduction > 1 and self.accepts(rgb):
            f = self.jpeg_reduction
        else:
            raise ValueError(f"expected a {self.src_width}x{self.src_height} frame, got "
                             f"{rgb.shape[1]}x{rgb.shape[0]}")
        if self.is_identity:
            return np.ascontiguousarray(rgb)
        x0, y0, cw, ch = (c // f for c in self.crop_xywh)
        window = rgb[y0:y0 + ch, x0:x0 + cw]
        if (cw, ch) == self.size:
            return np.ascontiguousarray(window)
        shrinking = self.width * self.height < cw * ch
        interp = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
        return np.ascontiguousarray(cv2.resize(window, self.size, interpolation=interp))

    # ---- records ---------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_json(obj: Mapping[str, Any]) -> FrameTransform:
        return FrameTransform(str(obj["mode"]), *(int(obj[k]) for k in (
            "src_width", "src_height", "width", "height", "crop_x0", "crop_y0", "crop_width",
            "crop_height")))

    def episode_record(self) -> dict[str, Any]:
        """The episode metadata's ``frame_transform`` record ({kind, source_size, size, crop_xywh})."""
        crop = self.mode == "centre_crop"
        return {"source_size": list(self.source_size), "size": list(self.size),
                "crop_xywh": list(self.crop_xywh) if crop else None,
                "kind": "crop+resize" if crop else ("resize" if self.size != self.source_size else "identity")}
