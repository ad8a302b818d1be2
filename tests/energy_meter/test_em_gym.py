"""The Gymnasium wrapper: per-episode energy through the Gymnasium API alone."""

from __future__ import annotations

import gymnasium
import pytest
from em_fakes import SyntheticCounter
from gymnasium import spaces

from energy_meter import EnergyMeter, Provenance, WindowResult
from energy_meter.gym import EnergyWrapper


class Corridor(gymnasium.Env):
    """Walk right ``length`` cells to terminate; every step takes 0.1 s on the given clock."""

    def __init__(self, clock, length: int = 5, max_steps: int = 50) -> None:
        self.clock, self.length, self.max_steps = clock, length, max_steps
        self.observation_space = spaces.Discrete(length + 1)
        self.action_space = spaces.Discrete(2)  # 0: stay, 1: right

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.steps = 0, 0
        return self.pos, {"start": True}

    def step(self, action):
        self.clock.advance(0.1)
        self.steps += 1
        self.pos += int(action)
        terminated = self.pos >= self.length
        truncated = not terminated and self.steps >= self.max_steps
        return self.pos, float(terminated), terminated, truncated, {"steps": self.steps}


def _meter(clock, watts=10.0):
    return EnergyMeter(discover_devices=False, rate_hz=0.01, clock=clock,
                       sources=[SyntheticCounter(lambda t: watts * t, clock, device="cpu:0")])


def test_energy_is_added_to_the_info_of_the_last_step_only(clock):
    env = EnergyWrapper(Corridor(clock, length=5), _meter(clock))
    _obs, info = env.reset(seed=0)
    assert info == {"start": True}
    for _ in range(4):
        *_, terminated, _truncated, info = env.step(1)
        assert "energy" not in info and not terminated
    *_, terminated, _truncated, info = env.step(1)
    assert terminated and info["steps"] == 5
    energy = info["energy"]
    assert energy["format"] == "energy-meter-window" and energy["name"] == "episode-0"
    assert energy["totals"]["all"]["energy_j"]["value"] == pytest.approx(5.0)  # 0.5 s at 10 W
    assert energy["duration_s"] == pytest.approx(0.5)
    assert WindowResult.from_dict(energy).total.energy_j.provenance is Provenance.COUNTER
    env.close()


def test_truncation_interrupted_episodes_and_meter_ownership(clock):
    meter = _meter(clock).start()
    env = EnergyWrapper(Corridor(clock, max_steps=3), meter, key="joules", name_prefix="ep")
    env.reset()
    *_, truncated, info = env.step(0)
    env.step(0)
    *_, truncated, info = env.step(0)
    assert truncated and info["joules"]["name"] == "ep-0"
    env.reset()
    env.step(1)
    env.reset()  # episode ep-1 cut short by a reset: still ended and kept
    env.step(1)
    env.close()  # ep-2 cut short by close
    assert [r.name for r in env.results] == ["ep-0", "ep-1", "ep-2"]
    assert [r.duration_s for r in env.results] == pytest.approx([0.3, 0.1, 0.1])
    assert meter.running  # a running meter passed in is left running
    meter.stop()


def test_wrapper_on_a_registered_gymnasium_env():
    """CartPole through gymnasium.make, real clock and whatever this machine measures."""
    env = EnergyWrapper(gymnasium.make("CartPole-v1"), EnergyMeter(rate_hz=50))
    assert env.meter.running
    for episode in range(2):
        env.reset(seed=episode)
        env.action_space.seed(episode)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            done = terminated or truncated
        assert info["energy"]["name"] == f"episode-{episode}"
        assert info["energy"]["duration_s"] > 0
        assert info["energy"]["utilization"]["cpu:all"]["provenance"] == "counter"
    env.close()
    assert not env.meter.running  # the wrapper started it, so it stopped it
