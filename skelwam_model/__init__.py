"""Skel-WAM model: the Video-Keypoint Mixture-of-Transformers and the causal Action Expert.

Entry points: :class:`SkelWAMConfig` (presets by name: :func:`skelwam_model.presets.load_preset`),
:class:`SkelWAM` (``losses(batch)``), :func:`sample` (V -> K -> A).
"""

import importlib

#: public name -> the module that defines it (imported on first use: the CLI reads the configs
#: without loading torch)
_EXPORTS = {
    "Observation": "inference.sampler", "Prediction": "inference.sampler", "Steps": "inference.sampler",
    "sample": "inference.sampler",
    "ActionExpertConfig": "modeling.config", "ClipConfig": "modeling.config", "Condition": "modeling.config",
    "FlowConfig": "modeling.config", "KeypointExpertConfig": "modeling.config", "SkelWAMConfig": "modeling.config",
    "VideoExpertConfig": "modeling.config", "VideoTimeAnchor": "modeling.config",
    "FlowScheduler": "modeling.flow", "LossTerms": "modeling.flow",
    "SkelWAM": "modeling.model", "TrainMode": "modeling.model",
    "MoT": "modeling.mot", "MoTInputs": "modeling.mot", "MoTOutputs": "modeling.mot",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ActionExpertConfig", "ClipConfig", "Condition", "FlowConfig", "KeypointExpertConfig", "SkelWAMConfig",
           "VideoExpertConfig", "VideoTimeAnchor", "FlowScheduler", "LossTerms", "SkelWAM", "TrainMode",
           "MoT", "MoTInputs", "MoTOutputs", "Observation", "Prediction", "Steps", "sample"]
