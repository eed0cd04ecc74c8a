"""The LeRobot v3.0 dataset every stage writes: schema, episode work area, pack, reader, validate."""

from ..video import VideoSettings
from .pack import pack
from .reader import DatasetReader
from .schema import OVERLAY_FEATURE, RGB_FEATURE, DatasetSpec, Feature
from .work import Dataset, EpisodeWriter

__all__ = ["Dataset", "DatasetReader", "DatasetSpec", "EpisodeWriter", "Feature", "VideoSettings",
           "RGB_FEATURE", "OVERLAY_FEATURE", "pack"]
