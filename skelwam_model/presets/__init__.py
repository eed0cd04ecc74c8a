"""The model presets, as data: one small file per preset (the way nanoGPT's ``config/*.py`` are),
holding only the values that differ from :class:`~skelwam_model.modeling.config.SkelWAMConfig`'s
defaults (the paper's real-robot model), optionally on top of another preset (``base``).

A preset file may set ``base`` (a preset name) and one dict per config part: ``clip``, ``video``,
``keypoint``, ``action``, ``flow`` (field -> value, as the part's dataclass takes them). Its
docstring says what the preset is for.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import replace

from ..modeling.config import SkelWAMConfig

#: config parts a preset may set (SkelWAMConfig fields)
PARTS = ("clip", "video", "keypoint", "action", "flow")
#: every preset, by name (the files of this folder)
PRESETS: tuple[str, ...] = tuple(sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")))


def load_preset(name: str) -> SkelWAMConfig:
    """The preset ``name`` as a SkelWAMConfig. KeyError (listing the presets) if unknown."""
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    values = importlib.import_module(f"{__name__}.{name}")
    unknown = sorted(k for k in vars(values) if not k.startswith("_") and k not in (*PARTS, "base"))
    if unknown:
        raise KeyError(f"preset {name!r} sets {', '.join(unknown)}; a preset sets only base, {', '.join(PARTS)}")
    cfg = load_preset(values.base) if hasattr(values, "base") else SkelWAMConfig()
    parts = {p: replace(getattr(cfg, p), **getattr(values, p)) for p in PARTS if hasattr(values, p)}
    return cfg.with_(**parts)


__all__ = ["PRESETS", "PARTS", "load_preset"]
