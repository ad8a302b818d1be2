"""The neuro-symbolic agent, as small parts with one configuration.

| module | what it does |
|---|---|
| :mod:`~nsm_agent.agent.config` | :class:`NSMAgentConfig`: every runtime constant and option, validated |
| :mod:`~nsm_agent.agent.groups` | its groups, one per concern, and their validation |
| :mod:`~nsm_agent.agent.tracker` | block estimates from perception: median windows, occlusion, anchors, held block |
| :mod:`~nsm_agent.agent.executor` | one operator's sub-policies; stall, timeout and empty-grasp checks |
| :mod:`~nsm_agent.agent.recovery` | the agent's modes and their one transition function; the back-off |
| :mod:`~nsm_agent.agent.planning` | problems from what is seen, the nearest legal configuration, strays |
| :mod:`~nsm_agent.agent.grasp_search` | where a retried grasp aims |
| :mod:`~nsm_agent.agent.flow` | between sub-steps and operators: hand-overs, recoveries, replans |
| :mod:`~nsm_agent.agent.failures` | sub-step failures (a kind and a reason) and the errors that end an episode |
| :mod:`~nsm_agent.agent.provenance` | what the model fixes about the configuration; the model's digest |
| :mod:`~nsm_agent.agent.core` | :class:`NSMAgent`, which wires them into the harness's agent protocol |
"""

from nsm_agent.agent.config import ConfigError, NSMAgentConfig
from nsm_agent.agent.core import NSMAgent
from nsm_agent.agent.executor import substep_timeouts
from nsm_agent.agent.failures import AgentFailure, Failure, FailureKind, PerceptionError
from nsm_agent.agent.grasp_search import horizontal_viewing_direction
from nsm_agent.agent.recovery import HOLD, Mode

__all__ = ["HOLD", "AgentFailure", "ConfigError", "Failure", "FailureKind", "Mode", "NSMAgent", "NSMAgentConfig",
           "PerceptionError", "horizontal_viewing_direction", "substep_timeouts"]
