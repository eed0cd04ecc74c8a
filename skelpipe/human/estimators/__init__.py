"""Hand-estimator registry: built-ins plus third-party plug-ins from the entry-point group
``skelpipe.estimators``.

A plug-in's entry point names a factory ``factory(options: EstimatorOptions, clip: Path) ->
HandEstimator``; it is created once per clip. See docs/estimators.md.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from pathlib import Path

from ...errors import BadConfig
from .base import EstimatorInfo, EstimatorOptions, EstimatorResources, HandDetection, HandEstimator

ENTRY_POINT_GROUP = "skelpipe.estimators"

BUILTIN: dict[str, str] = {
    "mediapipe": "skelpipe.human.estimators.mediapipe:create",
    "replay": "skelpipe.human.estimators.replay:create",
    "wilor": "skelpipe.human.estimators.wilor:create",
}

_registered: dict[str, object] = {}


def register_estimator(name: str, factory) -> None:
    """Register a factory in-process (tests, notebooks); entry points are the packaged route."""
    _registered[name] = factory


def available_estimators() -> dict[str, EstimatorInfo]:
    """Name -> info for built-ins, entry-point plug-ins and in-process registrations."""
    out = {name: EstimatorInfo(name, target) for name, target in BUILTIN.items()}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        out.setdefault(ep.name, EstimatorInfo(ep.name, ep.value, source=f"entry point ({ep.group})"))
    for name, factory in _registered.items():
        out[name] = EstimatorInfo(name, f"{getattr(factory, '__module__', '?')}:"
                                        f"{getattr(factory, '__qualname__', '?')}", source="registered")
    return out


def _load_factory(name: str):
    if name in _registered:
        return _registered[name]
    infos = available_estimators()
    if name not in infos:
        raise BadConfig(None, f"estimator: unknown {name!r}; available: {', '.join(sorted(infos))}")
    target = infos[name].target
    if infos[name].source == "builtin":
        module, _, attr = target.partition(":")
        return getattr(importlib.import_module(module), attr)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            return ep.load()
    raise BadConfig(None, f"estimator: {name!r} could not be loaded from {target}")


def create_estimator(name: str, options: EstimatorOptions, clip: Path | None) -> HandEstimator:
    """Build the estimator ``name`` for one clip (None: frames from elsewhere, e.g. a camera).
    Raises BadConfig, BadInput or MissingDependency."""
    return _load_factory(name)(options, None if clip is None else Path(clip))


def estimator_resources(name: str, options: EstimatorOptions) -> EstimatorResources:
    """What the estimator ``name`` needs per process: its factory's ``resources(options)``, or
    CPU only (see :class:`EstimatorResources`)."""
    declare = getattr(_load_factory(name), "resources", None)
    return declare(options) if callable(declare) else EstimatorResources()


__all__ = ["ENTRY_POINT_GROUP", "EstimatorInfo", "EstimatorOptions", "EstimatorResources", "HandDetection",
           "HandEstimator", "available_estimators", "create_estimator", "estimator_resources", "register_estimator"]
