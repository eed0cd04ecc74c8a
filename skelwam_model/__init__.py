"""Skel-WAM model: the Video-Keypoint Mixture-of-Transformers and the causal Action Expert.

Entry points: :class:`SkelWAMConfig` (presets by name: :func:`skelwam_model.presets.load_preset`),
:class:`SkelWAM` (``losses(batch)``), :func:`sample` (V -> K -> A).
"""

from .inference.sampler import Observation, Prediction, Steps, sample
from .modeling.config import (
                     ActionExpertConfig,
                     ClipConfig,
                     Condition,
                     FlowConfig,
                     KeypointExpertConfig,
                     SkelWAMConfig,
                     VideoExpertConfig,
                     VideoTimeAnchor,
)
from .modeling.flow import FlowScheduler, LossTerms
from .modeling.model import SkelWAM, TrainMode
from .modeling.mot import MoT, MoTInputs, MoTOutputs

__all__ = ["ActionExpertConfig", "ClipConfig", "Condition", "FlowConfig", "KeypointExpertConfig", "SkelWAMConfig",
           "VideoExpertConfig", "VideoTimeAnchor", "FlowScheduler", "LossTerms", "SkelWAM", "TrainMode",
           "MoT", "MoTInputs", "MoTOutputs", "Observation", "Prediction", "Steps", "sample"]
