"""Perception of the neuro-symbolic agent: 3-D block positions from the two cameras.

Colour segmentation in both images (:mod:`.segmentation`), blob features plus
proprioception (:mod:`.features`), per-axis gradient-boosted regressors trained on an NSM
collection's per-frame labels (:mod:`.model`, :mod:`.dataset`).
"""

from nsm_agent.perception.dataset import DatasetError, EpisodeFrames, NSMDataset
from nsm_agent.perception.model import (
    BlockPerception,
    ModelFileError,
    PerceivedBlock,
    dataset_samples,
    episode_samples,
)
from nsm_agent.perception.segmentation import COLOUR_HUES, Blob, UnknownColourError, find_blob

__all__ = [
    "COLOUR_HUES",
    "Blob",
    "BlockPerception",
    "DatasetError",
    "EpisodeFrames",
    "ModelFileError",
    "NSMDataset",
    "PerceivedBlock",
    "UnknownColourError",
    "dataset_samples",
    "episode_samples",
    "find_blob",
]
