"""Skills of the neuro-symbolic agent: diffusion sub-policies (so far the policy itself)."""

from nsm_agent.skills.diffusion import DiffusionConfig, DiffusionPolicy

__all__ = ["DiffusionConfig", "DiffusionPolicy"]
