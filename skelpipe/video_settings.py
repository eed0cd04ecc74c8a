"""The encoder settings of every dataset video (no PyAV import: configs and the dataset schema
carry them, and ``--help`` must not load the codec libraries). :mod:`skelpipe.video` encodes
with them."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

CODECS = {"h264": "libx264", "av1": "libsvtav1"}


@dataclass(frozen=True)
class VideoSettings:
    """Encoder settings, identical for every video of a dataset (so files concatenate by remux).

    codec: "h264" or "av1". crf: quality (lower = better). gop: keyframe interval in frames.
    preset: libx264 preset name or SVT-AV1 preset number.
    """

    codec: str = "h264"
    crf: int = 18
    gop: int = 10
    preset: str = "veryfast"
    pix_fmt: str = "yuv420p"

    def __post_init__(self) -> None:
        if self.codec not in CODECS:
            raise ValueError(f"codec must be one of {sorted(CODECS)}, got {self.codec!r}")

    @property
    def encoder(self) -> str:
        return CODECS[self.codec]

    def options(self) -> dict[str, str]:
        if self.codec == "h264":
            return {"crf": str(self.crf), "preset": self.preset, "bf": "0", "g": str(self.gop),
                    "keyint_min": str(self.gop), "sc_threshold": "0", "threads": "1",
                    "x264-params": "bframes=0:scenecut=0:sliced-threads=0:threads=1:lookahead-threads=1:"
                                   "sync-lookahead=0:deterministic=1:non-deterministic=0"
                                   + x264_asm_param()}
        preset = self.preset if self.preset.isdigit() else "12"
        return {"crf": str(self.crf), "preset": preset, "g": str(self.gop), "threads": "1",
                "svtav1-params": f"keyint={self.gop}:scd=0:lp=1:pin=0"}

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def av1() -> VideoSettings:
        return VideoSettings(codec="av1", crf=30, gop=2, preset="12")


@lru_cache(maxsize=1)
def x264_asm_param() -> str:
    """``:asm=...``: x264's SIMD paths up to AVX2, never AVX-512 ("" where /proc/cpuinfo is unreadable).

    With its AVX-512 code x264 now and then encoded identical frames to different bytes in one
    process (about 1 run in 100 of a 12-frame 64x48 clip, one frame's packet differing; never in
    1,600 runs without it), which broke byte-identical reruns (issues 12, 14). x264's SIMD paths
    are bit-exact with each other, so leaving AVX-512 out changes no output, and costs ~8 % of
    encode time at 640x480. Only instruction sets the CPU reports are named."""
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split("flags", 2)[1].split("\n", 1)[0].split())
    except (OSError, IndexError):
        return ""
    wanted = [("sse2", "MMX2,SSE,SSE2,SSE2Fast"), ("ssse3", "SSSE3"), ("sse4_2", "SSE4.2"), ("avx", "AVX"),
              ("fma", "FMA3"), ("bmi2", "BMI2"), ("avx2", "AVX2")]
    names = [name for flag, name in wanted if flag in flags]
    return ":asm=" + ",".join(names) if names else ""


__all__ = ["CODECS", "VideoSettings", "x264_asm_param"]
