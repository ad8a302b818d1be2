"""Gymnasium wrapper: every episode is a window, its result lands in ``info["energy"]``.

Needs the ``gym`` extra (``pip install 'energy-meter[gym]'``). An episode runs from
``reset()`` to the step that returns ``terminated`` or ``truncated``; that step's info gets
``info[key] = result.to_dict()`` (an ``energy-meter-window`` document). An episode cut
short by another ``reset()`` or ``close()`` is still ended and kept in ``wrapper.results``.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

try:
    import gymnasium
except ImportError as err:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "energy_meter.gym needs Gymnasium: pip install 'energy-meter[gym]'"
    ) from err

from energy_meter.meter import EnergyMeter
from energy_meter.result import WindowResult


class EnergyWrapper(gymnasium.Wrapper):
    """Measure each episode of ``env`` with ``meter`` (a new, started one if None).

    A meter the wrapper created or started is stopped by ``close()``; a running meter
    passed in is left running.
    """

    def __init__(
        self,
        env: gymnasium.Env,
        meter: EnergyMeter | None = None,
        *,
        key: str = "energy",
        name_prefix: str = "episode",
    ) -> None:
        super().__init__(env)
        self.meter = EnergyMeter() if meter is None else meter
        self._owns_meter = not self.meter.running
        if self._owns_meter:
            self.meter.start()
        self.key = key
        self.name_prefix = name_prefix
        self.episode = -1
        self.results: list[WindowResult] = []
        self._window: str | None = None

    def _finish(self) -> WindowResult | None:
        if self._window is None:
            return None
        result = self.meter.end(self._window)
        self._window = None
        self.results.append(result)
        return result

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """End an unfinished episode's window, then begin the next one and reset."""
        self._finish()
        self.episode += 1
        self._window = f"{self.name_prefix}-{self.episode}"
        self.meter.begin(self._window)
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step; at the episode's end add ``info[key]``."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            result = self._finish()
            if result is not None:
                info = {**info, self.key: result.to_dict()}
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """End an open episode window, stop the meter if the wrapper owns it, close the env."""
        if self.meter.running:
            self._finish()
            if self._owns_meter:
                self.meter.stop()
        super().close()
