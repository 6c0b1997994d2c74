"""Campaigns of recordings from the truth equations, in the project's CSV format, with the truth kept apart.

``out_dir/NAME.csv`` + ``NAME.json`` (sidecar: ``ballast_N`` and a free-text ``note`` only), ``out_dir/holdout/``
(a second realisation: other seeds of the same maneuvers), ``out_dir/truth/truth.json`` (effects, parameters,
coefficient perturbation, true start states, noise, sensor settings) and ``out_dir/truth/NAME.csv`` (true
states at 10 Hz). Nothing outside ``truth/`` says what the truth is. Recordings (*.csv/*.json) an earlier campaign
left in these folders are removed (listed in ``Campaign.removed``), so ``out_dir/*.csv`` is exactly this campaign.
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .dynamics import LIBRARY_EFFECTS, OUTSIDE_EFFECTS, check_effects
from .maneuvers import DEFAULT_MANEUVERS, MANEUVERS, Plan, depth_controller
from .sensors import (
    CHANNEL_ORDER,
    GROUP_OF,
    STATE_ORDER,
    log_table,
    resolve_channels,
    resolve_noise,
    resolve_rates,
    sample_plan,
)
from .simulate import TrueRun, simulate
from .vehicle import TruthVehicle, load_truth_vehicle

EffectSpec = str | Mapping[str, Mapping[str, float]] | None


@dataclass
class Campaign:
    """Paths of what :func:`campaign` wrote, and the truth (also in ``truth_path``)."""

    out_dir: Path
    recordings: list[Path]
    holdout: list[Path]
    truth_path: Path
    truth: dict[str, Any] = field(default_factory=dict)
    true_runs: dict[str, TrueRun] = field(default_factory=dict, repr=False)
    removed: list[Path] = field(default_factory=list)  # stale recordings of an earlier campaign in out_dir

    @property
    def sidecars(self) -> list[Path]:
        return [p.with_suffix(".json") for p in [*self.recordings, *self.holdout]]


# ---------------------------------------------------------------------- small helpers
def atomic_write(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def parse_effects(spec: EffectSpec) -> dict[str, dict[str, float]]:
    """A mapping, JSON text, or ``'name:param=value,...;name:...'`` -> validated ``{name: {param: value}}``."""
    if spec is None or spec == "":
        return {}
    if isinstance(spec, Mapping):
        return check_effects(spec)
    text = spec.strip()
    if text.startswith("{"):
        return check_effects(json.loads(text))
    out: dict[str, dict[str, float]] = {}
    for part in filter(None, (p.strip() for p in re.split(r"[;\s]+(?=[a-z_]+:)", text))):
        m = re.fullmatch(r"([a-z_]+)\s*:\s*(.*)", part)
        if not m:
            raise ValueError(f"cannot parse effect {part!r}: expected NAME:param=value,...")
        params: dict[str, float] = {}
        for kv in filter(None, (s.strip() for s in m.group(2).split(","))):
            if "=" not in kv:
                raise ValueError(f"effect {m.group(1)}: {kv!r} is not param=value")
            k, v = (s.strip() for s in kv.split("=", 1))
            try:
                params[k] = float(v)
            except ValueError:
                raise ValueError(f"effect {m.group(1)}: {k} = {v!r} is not a number") from None
        out[m.group(1)] = params
    return check_effects(out)


def _csv_text(t: np.ndarray, cols: Mapping[str, np.ndarray], thrust: np.ndarray) -> str:
    names = [c for c in CHANNEL_ORDER if c in cols]
    header = ["t", *names, "T_port", "T_stbd", "T_fore", "T_aft"]
    lines = [",".join(header)]
    for i, ti in enumerate(t):
        cells = [f"{ti:.3f}"]
        for c in names:
            v = cols[c][i]
            cells.append("" if not math.isfinite(v) else f"{v:.6g}")
        cells.extend(f"{v:.6g}" for v in thrust[i])
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def _state_csv(run: TrueRun) -> str:
    header = ["t", *STATE_ORDER, "F_port", "F_stbd", "F_fore", "F_aft", "T_port", "T_stbd", "T_fore", "T_aft"]
    cmd = run.schedule.command(run.t)
    lines = [",".join(header)]
    for i, ti in enumerate(run.t):
        vals = [*run.state[i], *run.thrust[i], *cmd[i]]
        lines.append(",".join([f"{ti:.3f}", *(f"{v:.9g}" for v in vals)]))
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- one recording
def record(
    plan: Plan,
    vehicle: TruthVehicle,
    effects: Mapping[str, Mapping[str, float]],
    *,
    channels: Sequence[str],
    rates: Mapping[str, float],
    noise: Mapping[str, float],
    jitter: float,
    heading: str,
    heading_bias: float,
    rng: np.random.Generator,
    truth_rate: float = 10.0,
) -> tuple[str, TrueRun]:
    """Simulate ``plan`` and return (CSV text as logged, true run at ``truth_rate``)."""
    dur = plan.schedule.duration
    groups = sorted({GROUP_OF[c] for c in channels})
    sp = sample_plan(dur, groups, rates, jitter, rng)
    grid = np.arange(int(math.floor(dur * truth_rate + 1e-9)) + 1) / truth_rate
    t_eval = np.unique(np.concatenate([sp.all_instants(), grid]))
    ctrl = depth_controller(plan.depth_hold, rng) if plan.depth_hold is not None else None
    run = simulate(vehicle, plan.schedule, t_eval, eta0=plan.eta0, nu0=plan.nu0, effects=effects,
                   ballast=plan.ballast, controller=ctrl, name=plan.name)
    true_at = {g: run.state[np.searchsorted(t_eval, sp.instants[g])] for g in groups}
    t, cols, thrust = log_table(sp, true_at, channels, run.schedule.times, run.schedule.at, noise, rng,
                                heading=heading, heading_bias=heading_bias, duration=dur)
    gi = np.searchsorted(t_eval, grid)
    truth_run = TrueRun(grid, run.state[gi], run.thrust[gi], run.schedule, run.nfev)
    return _csv_text(t, cols, thrust), truth_run


# ---------------------------------------------------------------------- campaigns
def campaign(
    out_dir: str | Path,
    *,
    effects: EffectSpec = None,
    unknown: EffectSpec = None,
    channels: str | Sequence[str] = "nav",
    seed: int = 0,
    coefficient_error: float = 0.0,
    maneuvers: Sequence[str | Plan] | None = None,
    holdout: bool = True,
    noise: float | Mapping[str, float] | None = None,
    heading: str = "wrapped",
    rates: float | str | Mapping[str, float] = 10.0,
    jitter: float = 0.0,
    heading_bias: float | str = 0.0,
    coefficients: str | Mapping[str, float] = "final",
    mass: str = "components",
) -> Campaign:
    """Write a campaign of truth recordings to ``out_dir`` (see the module docstring) and return its paths.

    Args:
        effects: library effects (``autolycus_mj.effects`` names and parameters), as a mapping or
            ``'thruster_lag:tau=0.5;current:vx=0.05,vy=0'``.
        unknown: effects outside the library (``hull_lift``, ``bent_fin``, ``yaw_bias``), same forms.
        channels: ``"real"`` (u z theta psi), ``"ahrs"`` (z phi theta psi p q r), ``"nav"`` (all 12) or a list.
        seed: every random draw (maneuvers, start states, coefficient error, noise, jitter) follows from it.
        coefficient_error: relative error of the truth's coefficients and inertias against the vehicle file's
            set (each off by 1/2 to 1 times this, random sign), emulating an honestly wrong baseline.
        maneuvers: names from :data:`MANEUVERS` (default surge, descent, turn, depth_steps) or :class:`Plan`.
        holdout: also write a second realisation of every maneuver to ``out_dir/holdout``.
        noise: ``None`` realistic defaults (depth 0.02 m, angles 0.3 deg, speeds 0.01 m/s, rates 0.3 deg/s,
            x/y 0.05 m), a scale factor, or ``{channel: std}``.
        heading: ``"wrapped"`` (+-pi) or ``"unwrapped"`` (continuous).
        rates: Hz for every sensor group, ``"logger"`` (depth 5, AHRS 20, DVL 2, position 1 Hz), or
            ``{group: Hz}`` (groups depth, ahrs, dvl, pos).
        jitter: std (s) of each sample's true instant about its nominal time.
        heading_bias: constant AHRS heading offset (rad), or ``"random"`` (uniform +-3 deg, seeded).
        coefficients: the vehicle file's coefficient set (``"final"``/``"strip"``) or a full mapping.
        mass: ``"components"`` (Table 4-1 summed) or ``"thesis"`` (section 4.4 as printed).
    """
    out = Path(out_dir)
    lib = parse_effects(effects)
    outside = parse_effects(unknown)
    both = {**lib, **outside}
    if set(lib) & set(outside):
        raise ValueError(f"effect(s) {sorted(set(lib) & set(outside))} given both as effects and unknown")
    chans = resolve_channels(channels)
    sig = resolve_noise(noise, chans)
    rate_map = resolve_rates(rates)
    names = list(maneuvers) if maneuvers is not None else list(DEFAULT_MANEUVERS)
    for m in names:
        if isinstance(m, str) and m not in MANEUVERS:
            raise ValueError(f"unknown maneuver {m!r}; known: {sorted(MANEUVERS)}")
    ss = np.random.SeedSequence(int(seed))
    s_coef, s_fit, s_hold, s_sens, s_bias = ss.spawn(5)
    base = load_truth_vehicle(coefficients, mass=mass)
    vehicle, factors = base.perturbed(float(coefficient_error), np.random.default_rng(s_coef))
    if heading_bias == "random":
        bias = float(np.random.default_rng(s_bias).uniform(-math.radians(3.0), math.radians(3.0)))
    elif isinstance(heading_bias, str):
        raise ValueError(f"heading_bias = {heading_bias!r}: a number (rad) or 'random'")
    else:
        bias = float(heading_bias)
    sens_rng = np.random.default_rng(s_sens)

    sets: list[tuple[str, np.random.SeedSequence]] = [("fit", s_fit)]
    if holdout:
        sets.append(("holdout", s_hold))
    paths: dict[str, list[Path]] = {"fit": [], "holdout": []}
    truth_recs: dict[str, list[dict[str, Any]]] = {"fit": [], "holdout": []}
    runs: dict[str, TrueRun] = {}
    written: set[Path] = {(out / "truth" / "truth.json").resolve()}
    for label, sseq in sets:
        per_man = sseq.spawn(len(names))
        used: dict[str, int] = {}
        for m, mseq in zip(names, per_man, strict=True):
            plan = m if isinstance(m, Plan) else MANEUVERS[m](np.random.default_rng(mseq))
            used[plan.name] = used.get(plan.name, 0) + 1
            stem = plan.name if used[plan.name] == 1 else f"{plan.name}_{used[plan.name]}"
            text, run = record(plan, vehicle, both, channels=chans, rates=rate_map, noise=sig, jitter=jitter,
                               heading=heading, heading_bias=bias, rng=sens_rng)
            folder = out if label == "fit" else out / "holdout"
            csv_path = atomic_write(folder / f"{stem}.csv", text)
            side = {"ballast_N": plan.ballast, "note": f"{plan.name}: {plan.note}"}
            atomic_write(csv_path.with_suffix(".json"), json.dumps(side, indent=2) + "\n")
            tdir = out / "truth" / ("holdout" if label == "holdout" else "")
            atomic_write(tdir / f"{stem}.csv", _state_csv(run))
            written |= {csv_path.resolve(), csv_path.with_suffix(".json").resolve(), (tdir / f"{stem}.csv").resolve()}
            paths[label].append(csv_path)
            runs[f"{label}/{stem}"] = run
            truth_recs[label].append({
                "name": stem, "maneuver": plan.name, "csv": str(csv_path.relative_to(out)),
                "initial_state": {"eta": list(plan.eta0), "nu": list(plan.nu0)}, "ballast_N": plan.ballast,
                "depth_hold": plan.depth_hold, "switch_times": list(run.schedule.times),
                "commands": [list(c) for c in run.schedule.commands],
                "true_states": str((tdir / f"{stem}.csv").relative_to(out)),
            })
    truth = {
        "generator": "autolycus_mj.truth (independent implementation of Tang 1999 eqs. 3.33-3.38, DOP853)",
        "seed": int(seed),
        "effects": {k: {**LIBRARY_EFFECTS[k], **v} for k, v in lib.items()},
        "unknown": {k: {**OUTSIDE_EFFECTS[k], **v} for k, v in outside.items()},
        "coefficient_set": coefficients if isinstance(coefficients, str) else "mapping",
        "coefficient_error": float(coefficient_error),
        "coefficient_factors": factors,
        "coefficients_true": dict(vehicle.coefficients),
        "coefficients_base": dict(base.coefficients),
        "mass": {"m": vehicle.m, "rg": list(vehicle.rg), "rb": list(vehicle.rb), "inertia_true": list(vehicle.inertia),
                 "inertia_base": list(base.inertia), "source": mass},
        "channels": list(chans), "noise": sig,
        "rates_hz": {g: rate_map[g] for g in sorted({GROUP_OF[c] for c in chans})},
        "jitter_s": float(jitter), "heading": heading, "heading_bias_rad": bias,
        "recordings": truth_recs["fit"], "holdout": truth_recs["holdout"],
    }
    tpath = atomic_write(out / "truth" / "truth.json", json.dumps(truth, indent=2) + "\n")
    removed = _remove_stale(out, written)
    return Campaign(out, paths["fit"], paths["holdout"], tpath, truth, runs, removed)


def _remove_stale(out: Path, written: set[Path]) -> list[Path]:
    """Remove recordings left in the campaign's folders by an earlier campaign (a diagnosis reading
    ``out_dir/*.csv`` must see exactly this campaign): only files this module writes (a CSV whose header is a
    recording's or a true-state table's, a sidecar holding only ballast_N/note, a truth.json of this generator).
    Anything else is left alone."""
    removed = []
    for folder in (out, out / "holdout", out / "truth", out / "truth" / "holdout"):
        if not folder.is_dir():
            continue
        for p in sorted(folder.iterdir()):
            if p.is_file() and p.suffix in (".csv", ".json") and p.resolve() not in written and _ours(p):
                p.unlink()
                removed.append(p)
    return removed


def _ours(p: Path) -> bool:
    try:
        if p.suffix == ".csv":
            with p.open(encoding="utf-8") as f:
                head = f.readline().strip().split(",")
            return head[:1] == ["t"] and head[-4:] == ["T_port", "T_stbd", "T_fore", "T_aft"]
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    if not isinstance(d, dict):
        return False
    return (set(d) <= {"ballast_N", "note"} and "ballast_N" in d) or str(d.get("generator", "")).startswith(
        "autolycus_mj.truth")
