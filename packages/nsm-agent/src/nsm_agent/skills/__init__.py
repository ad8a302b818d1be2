"""Skills of the neuro-symbolic agent: each learned operator as four diffusion sub-policies.

Demonstrations cut into sub-steps (:mod:`.demonstrations`), the features a sub-policy sees
(:mod:`.features`), the policy (:mod:`.diffusion`), training it and its termination
classifier (:mod:`.training`), and a model's trained skills run step by step
(:mod:`.library`). The policy and its configuration are re-exported here.
"""

from nsm_agent.skills.diffusion import DiffusionConfig, DiffusionPolicy

__all__ = ["DiffusionConfig", "DiffusionPolicy"]
