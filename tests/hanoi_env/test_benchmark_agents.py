"""hanoi-bench agents: protocol checks, requirements, entry-point discovery, bad names."""

import numpy as np
import pytest

from hanoi_env.benchmark.agents import (
    ALL_CAMERAS,
    Agent,
    AgentRef,
    AgentRequirements,
    PlannerGuidedAgent,
    RandomAgent,
    ScriptedAgent,
    installed_agents,
    resolve_agent,
)
from hanoi_env.benchmark.errors import (
    AgentLoadError,
    AgentProtocolError,
    AgentUnavailableError,
    UnknownAgentError,
)


class NoAct:
    def reset(self, observation, info):
        pass


class CameraAgent:
    cameras = ("wrist_image",)

    def reset(self, observation, info):
        pass

    def act(self, observation):
        return np.zeros(7)


class GuidedWithoutCommand:
    planner_guided = True

    def reset(self, observation, info):
        pass

    def act(self, observation):
        return np.zeros(7)


class BadCamera:
    cameras = ("frontview_image",)

    def reset(self, observation, info):
        pass

    def act(self, observation):
        return np.zeros(7)


class NotReady:
    @staticmethod
    def availability():
        return "no trained artifacts in /nowhere; run `nsm-agent train`"

    def reset(self, observation, info):
        pass

    def act(self, observation):
        return np.zeros(7)


def test_builtin_agents_are_discovered_through_entry_points():
    agents = installed_agents()
    assert agents["scripted"].target == "hanoi_env.benchmark.agents:ScriptedAgent"
    assert agents["random"].target == "hanoi_env.benchmark.agents:RandomAgent"
    assert agents["scripted"].distribution.startswith("hanoi-env ")
    ref = resolve_agent("scripted")
    assert ref.label() == "scripted (privileged)"
    assert resolve_agent("random").label() == "random"


def test_requirements_decide_obs_mode_and_cameras():
    scripted = AgentRequirements.of(ScriptedAgent)
    assert scripted.privileged and scripted.obs_mode == "state" and scripted.cameras == ()
    assert set(scripted.observation_keys()) == {"state", "block_pos", "block_quat", "blocks_present"}
    rnd = AgentRequirements.of(RandomAgent)
    assert not rnd.privileged and rnd.obs_mode == "rgb" and rnd.observation_keys() == ("state",)
    default = AgentRequirements.of(object())  # nothing declared: both cameras, rgb
    assert default.cameras == ALL_CAMERAS and default.obs_mode == "rgb"
    assert AgentRequirements.of(CameraAgent).observation_keys() == ("wrist_image", "state")
    with pytest.raises(AgentProtocolError, match="frontview_image"):
        AgentRequirements.of(BadCamera)


def test_protocols_are_structural():
    assert isinstance(RandomAgent(), Agent)
    assert isinstance(CameraAgent(), Agent)
    assert not isinstance(NoAct(), Agent)

    class Guided:
        planner_guided = True

        def reset(self, observation, info):
            pass

        def act(self, observation, command):
            return np.zeros(7)

    assert isinstance(Guided(), PlannerGuidedAgent)


def test_module_target_and_protocol_errors():
    ref = resolve_agent(f"{__name__}:CameraAgent")
    assert ref.name == ref.target and ref.requirements().cameras == ("wrist_image",)
    assert isinstance(ref.build(), CameraAgent)
    with pytest.raises(AgentProtocolError, match="no act"):
        resolve_agent(f"{__name__}:NoAct").build()
    with pytest.raises(AgentProtocolError, match="command"):
        resolve_agent(f"{__name__}:GuidedWithoutCommand").build()
    with pytest.raises(AgentLoadError, match="No module named"):
        resolve_agent("no_such_module_xyz:Agent")
    with pytest.raises(AgentLoadError, match=r"does not take the option.*'temperature'; valid options: seed"):
        AgentRef("random", "hanoi_env.benchmark.agents:RandomAgent", {"temperature": 3}).build()
    reason = AgentRef("random", "hanoi_env.benchmark.agents:RandomAgent", {"temperature": 3}).availability()
    assert reason == "unknown option 'temperature'; valid options: seed"


def test_unknown_agent_lists_the_installed_ones():
    with pytest.raises(UnknownAgentError) as err:
        resolve_agent("nsm-typo")
    msg = str(err.value)
    assert "nsm-typo" in msg and "random" in msg and "scripted" in msg and "hanoi_env.agents" in msg


def test_unavailable_agent_says_why():
    ref = resolve_agent(f"{__name__}:NotReady")
    assert "trained artifacts" in ref.availability()
    with pytest.raises(AgentUnavailableError, match="nsm-agent train"):
        ref.build()


def test_random_agent_is_seeded_by_the_episode():
    a, b = RandomAgent(), RandomAgent()
    a.reset({}, {"episode_seed": 3})
    b.reset({}, {"episode_seed": 3})
    x, y = a.act({}), b.act({})
    assert x.shape == (7,) and x.dtype == np.float32 and np.all(np.abs(x) <= 1)
    np.testing.assert_array_equal(x, y)
    b.reset({}, {"episode_seed": 4})
    assert not np.array_equal(a.act({}), b.act({}))


def test_scripted_agent_rejects_unknown_expert_options():
    with pytest.raises(AgentLoadError, match="gain_typo"):
        ScriptedAgent(gain_typo=3)
    assert ScriptedAgent(gain=10.0)._config.gain == 10.0
