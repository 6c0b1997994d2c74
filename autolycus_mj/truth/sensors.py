"""A logger's view of a true run: sensor groups at their own rates, jitter, noise, heading bias and wrapping.

Sensor groups (each samples all its channels at once, on its own clock):

=======  ====================================  ===========================
group    channels                              ``rates="logger"`` (Hz)
=======  ====================================  ===========================
depth    z                                     5
ahrs     phi theta psi p q r                   20
dvl      u v w                                 2
pos      x y                                   1
=======  ====================================  ===========================

A sample is taken at ``k / rate + N(0, jitter)`` (true instant; the state is evaluated there) and logged with
that time rounded to the logger's 1 ms resolution. Rows are the union of all logged times (plus every command
switch, where the logger writes the new command), with empty cells where a channel has no sample. The thrust
columns hold the COMMANDED thrust at each row's time (what the logger knows), never the actual thrust.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

CHANNEL_ORDER: tuple[str, ...] = ("u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi")
STATE_ORDER: tuple[str, ...] = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
GROUPS: dict[str, tuple[str, ...]] = {
    "depth": ("z",), "ahrs": ("phi", "theta", "psi", "p", "q", "r"), "dvl": ("u", "v", "w"), "pos": ("x", "y"),
}
GROUP_OF: dict[str, str] = {c: g for g, cs in GROUPS.items() for c in cs}
LOGGER_RATES: dict[str, float] = {"depth": 5.0, "ahrs": 20.0, "dvl": 2.0, "pos": 1.0}
CHANNEL_SETS: dict[str, tuple[str, ...]] = {
    "real": ("u", "z", "theta", "psi"),  # what Autolycus logged (speed sensor, depth sensor, pitch, heading)
    "ahrs": ("z", "phi", "theta", "psi", "p", "q", "r"),
    "nav": CHANNEL_ORDER,
}
# 1 sigma, SI: depth sensor, position fix, attitude, speed log, rate gyro
DEFAULT_NOISE: dict[str, float] = {
    "z": 0.02, "x": 0.05, "y": 0.05,
    "phi": math.radians(0.3), "theta": math.radians(0.3), "psi": math.radians(0.3),
    "u": 0.01, "v": 0.01, "w": 0.01,
    "p": math.radians(0.3), "q": math.radians(0.3), "r": math.radians(0.3),
}
TIME_RESOLUTION = 1e-3  # s


def resolve_channels(channels: str | Sequence[str]) -> tuple[str, ...]:
    if isinstance(channels, str):
        if channels in CHANNEL_SETS:
            return CHANNEL_SETS[channels]
        channels = [c.strip() for c in channels.split(",") if c.strip()]
    bad = [c for c in channels if c not in CHANNEL_ORDER]
    if bad or not channels:
        raise ValueError(f"channels {list(channels)!r}: use one of {sorted(CHANNEL_SETS)} or a list of "
                         f"{list(CHANNEL_ORDER)} (unknown: {bad})")
    return tuple(c for c in CHANNEL_ORDER if c in channels)


def resolve_noise(noise: float | Mapping[str, float] | None, channels: Sequence[str]) -> dict[str, float]:
    """``None``: the defaults; a number: scale factor on the defaults; a mapping: stds (others default)."""
    if noise is None:
        return {c: DEFAULT_NOISE[c] for c in channels}
    if isinstance(noise, Mapping):
        bad = set(noise) - set(CHANNEL_ORDER)
        if bad:
            raise ValueError(f"noise: unknown channel(s) {sorted(bad)}")
        out = {c: float(noise.get(c, DEFAULT_NOISE[c])) for c in channels}
    else:
        out = {c: float(noise) * DEFAULT_NOISE[c] for c in channels}
    for c, v in out.items():
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"noise for {c} = {v!r} must be a finite std >= 0")
    return out


def resolve_rates(rates: float | str | Mapping[str, float]) -> dict[str, float]:
    if isinstance(rates, str):
        if rates != "logger":
            raise ValueError(f"rates = {rates!r}: use a number (Hz), 'logger', or a mapping group -> Hz")
        return dict(LOGGER_RATES)
    if isinstance(rates, Mapping):
        bad = set(rates) - set(GROUPS)
        if bad:
            raise ValueError(f"rates: unknown sensor group(s) {sorted(bad)}; groups are {sorted(GROUPS)}")
        out = {g: float(rates.get(g, 10.0)) for g in GROUPS}
    else:
        out = {g: float(rates) for g in GROUPS}
    for g, f in out.items():
        if not (math.isfinite(f) and 0 < f <= 1000):
            raise ValueError(f"rate of {g} = {f!r} Hz must be in (0, 1000]")
    return out


@dataclass
class SamplePlan:
    """Where each group samples: true instants and logged (rounded) times."""

    instants: dict[str, np.ndarray]
    logged: dict[str, np.ndarray]

    def all_instants(self) -> np.ndarray:
        return np.unique(np.concatenate([*self.instants.values()])) if self.instants else np.zeros(0)


def sample_plan(duration: float, groups: Sequence[str], rates: Mapping[str, float], jitter: float,
                rng: np.random.Generator) -> SamplePlan:
    if not (math.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"jitter = {jitter!r} s must be >= 0")
    inst, logged = {}, {}
    for g in groups:
        f = rates[g]
        k = np.arange(int(math.floor(duration * f + 1e-9)) + 1)
        t = k / f
        if jitter > 0:
            t = np.clip(t + rng.normal(0.0, jitter, len(t)), 0.0, duration)
            t.sort()
        lt = np.round(t / TIME_RESOLUTION) * TIME_RESOLUTION
        keep = np.r_[True, np.diff(lt) > 0.5 * TIME_RESOLUTION]
        inst[g], logged[g] = t[keep], lt[keep]
    return SamplePlan(inst, logged)


def wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def log_table(
    plan: SamplePlan,
    true_at: dict[str, np.ndarray],  # group -> (n_samples, 12) true state at plan.instants[group]
    channels: Sequence[str],
    command_times: Sequence[float],
    command_at: Callable[[float], Sequence[float]],
    noise: Mapping[str, float],
    rng: np.random.Generator,
    *,
    heading: str = "wrapped",
    heading_bias: float = 0.0,
    duration: float,
) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """(t, channel columns with NaN gaps, commanded thrust (T, 4)) as the logger writes them."""
    if heading not in ("wrapped", "unwrapped"):
        raise ValueError(f"heading = {heading!r}: use 'wrapped' or 'unwrapped'")
    sw = np.round(np.asarray([t for t in command_times if 0 <= t <= duration]) / TIME_RESOLUTION) * TIME_RESOLUTION
    t_all = np.unique(np.round(np.concatenate([*plan.logged.values(), sw]) / TIME_RESOLUTION).astype(np.int64))
    t = t_all * TIME_RESOLUTION
    cols: dict[str, np.ndarray] = {}
    for c in channels:
        g = GROUP_OF[c]
        col = np.full(len(t), np.nan)
        idx = np.searchsorted(t_all, np.round(plan.logged[g] / TIME_RESOLUTION).astype(np.int64))
        val = true_at[g][:, STATE_ORDER.index(c)] + rng.normal(0.0, noise[c], len(idx))
        if c == "psi":
            val = val + heading_bias
            if heading == "wrapped":
                val = wrap(val)
        col[idx] = val
        cols[c] = col
    # the command is logged as it stands at the row's logged time (a switch row carries the new command)
    thrust = np.array([list(command_at(float(tt))) for tt in t], dtype=np.float64).reshape(len(t), 4)
    return t, cols, thrust
