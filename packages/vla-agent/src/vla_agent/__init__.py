"""vla-agent: pi0-family Vision-Language-Action agents for the Hanoi benchmark.

So far: observation preprocessing for pi0 inputs (:mod:`vla_agent.preprocess`).
"""

from vla_agent.preprocess import PI0_IMAGE_SIZE, resize_with_pad, to_lerobot_frame

__version__ = "0.1.0"
__all__ = ["PI0_IMAGE_SIZE", "__version__", "resize_with_pad", "to_lerobot_frame"]
