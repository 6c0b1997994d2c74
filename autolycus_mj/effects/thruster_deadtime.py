"""A pure delay of the thrust command (controller, telemetry or motor-driver latency)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ._base import Effect, Param, column, pm
from .thruster_lag import _no_thrust


def _delay(e: Any, state: Any, command: np.ndarray, dt: float) -> np.ndarray:
    """The command ``delay_steps`` physics steps ago, from the state's buffer (which this advances)."""
    k = state.buffer.shape[1]
    if k == 0:
        return command
    # command delayed by delay_steps: index k - delay_steps into [buffer..., current]
    hist = np.concatenate([state.buffer, command[:, None, :]], axis=1)
    idx = k - state.delay_steps
    cmd = hist[np.arange(hist.shape[0]), idx]
    state.buffer = hist[:, 1:, :]
    return cmd


def _validate(p: Mapping[str, float]) -> None:
    if p["delay"] < 0:
        raise ValueError(f"thruster_deadtime.delay = {p['delay']} must be >= 0 s")


EFFECT = Effect(
    name="thruster_deadtime",
    summary="pure delay of the thrust command (rounded to whole physics steps)",
    params=(Param("delay", "s", 0.0, "dead time between command and thrust", lower=0.0, random=(0.02, 0.1),
                  fit=(0.0, 2.0), scale=0.2, typical=0.4, fd=0.04),),
    fields={"delay": column("thruster_deadtime", "delay")},
    validate=_validate,
    active=lambda e: bool((e.delay > 0).any()),
    thrust=("delay", _delay),  # the compiled kernel gets the delayed thrust from the numpy chain (THRUST_GIVEN)
    starts=lambda dq, thrust: [{"thruster_deadtime.delay": 0.15}, {"thruster_deadtime.delay": 0.5}],
    not_testable=_no_thrust,
    explain=lambda p, c, s: (f"thrust starts {pm(p['delay'], c.get('delay'), '.2f')} s after the command: a dead "
                             f"time in the command chain (controller, telemetry or motor-driver latency)"),
)
