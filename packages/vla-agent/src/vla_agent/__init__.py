"""vla-agent: pi0-family Vision-Language-Action agents for the Hanoi benchmark.

- :mod:`vla_agent.conventions`: the conventions between env and policy, recorded per checkpoint;
- :mod:`vla_agent.adapter`: observation -> request, action chunk -> env actions;
- :mod:`vla_agent.backends`: ``lerobot`` (in-process) and ``openpi`` (remote server);
- :mod:`vla_agent.agent`: the harness agents ``vla-e2e`` and ``vla-pg``;
- :mod:`vla_agent.finetune`, :mod:`vla_agent.server`, :mod:`vla_agent.backbones`, :mod:`vla_agent.cli`.

Importing the package loads only numpy and Pillow; torch, LeRobot and openpi-client load
with the backend that needs them.
"""

from vla_agent.conventions import Conventions
from vla_agent.preprocess import PI0_IMAGE_SIZE, resize_with_pad, to_lerobot_frame

__version__ = "0.2.0"
__all__ = ["PI0_IMAGE_SIZE", "Conventions", "__version__", "resize_with_pad", "to_lerobot_frame"]
