"""``autolycus-mj diagnose``: find where model and recordings disagree, name the missing physics, add it,
refit, and score the improvement on recordings the fit did not see.

1. Baseline: the coefficients the data excite are refitted (simulation error, multiple shooting); the
   mismatch is located by channel/DOF, recording, time window and regime.
2. Candidates: every effect of the library is refitted together with the baseline coefficients (all
   candidates and their multi-starts in one batched simulation per iteration) and accepted when the
   improvement is significant (F-test with the residuals' effective sample size, BIC), its parameters are
   identified with CIs excluding the neutral value, and it explains a material part of the remaining misfit.
   Greedy forward selection adds the best and repeats until no candidate is accepted.
3. Two candidates that fit equally well are reported as undecided, with the maneuver that would separate them.
4. A significant residual left after that is reported as unexplained, with the signals it follows.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

import numpy as np
import scipy.stats
from threadpoolctl import threadpool_limits

from ...effects import EFFECT_PARAMETERS, Effects, effects_from_json
from ...recording import THRUST_COLUMNS, Recording, atomic_write_text
from ...vehicle import Coefficients, Vehicle, load_vehicle
from .batch import Evaluator, SimulatorFactory, prepare
from .common import (
    DEFAULT_NOISE,
    DOF,
    INTEGRATING,
    STATE_INDEX,
    UNIT,
    display_scale,
    load_recordings,
    smooth_derivative,
    wrap,
)
from .fit import (
    HOLDOUT_HORIZON,
    START_WINDOW,
    WEAK_START_PRIOR,
    estimate_starts,
    free_run_states,
    holdout_predictions,
    init_defs,
    initial_states,
    nrmse,
    select_coefficients,
    summarize,
)
from .library import CANDIDATES, LOCATORS, explain, not_testable_reason, separating_words, starts
from .library import neutral as effect_neutral
from .lm import LMResult, Problem, Race, levenberg_marquardt, run_concurrently, run_one
from .params import INIT_STATE, ParamDef, ParamSpace, coefficient_param, effect_param, with_start

DEFAULT_SPLIT = 0.7  # without --holdout: fit on the first 70 % of each recording, score on the rest


@dataclass
class Criteria:
    """Acceptance rules for a candidate effect."""

    alpha: float = 1e-4  # F-test level (about 1e-3 over the 9 candidates, Bonferroni)
    min_delta_bic: float = 10.0  # "very strong" evidence
    min_fraction: float = 0.2  # share of the current model's excess misfit it must remove
    # ... and chi^2 per residual it must remove (practical significance): 0.05 of the noise variance, i.e.
    # predictions changed by ~0.2 sigma RMS. At 0.01 a clean truth campaign (baseline chi^2/N 0.998) got
    # linear_damping named for removing 0.017 per residual: what the simulator's own time stepping leaves
    # against an exact integrator (measured: the turn's heading 0.18 sigma RMS off at dt = 0.01 s)
    min_chi2_per_sample: float = 0.05
    undecided_chi2: float = 10.0  # two candidates closer than this (effective chi^2) fit equally well
    # ... or closer than this share of the improvement the better one brings (with thousands of residuals and a
    # model that is never exact, a difference of 0.1 % of the evidence is no basis for choosing)
    undecided_fraction: float = 0.01
    unexplained_ratio: float = 1.3  # residual variance / noise variance of a channel that counts as misfit
    unexplained_z: float = 5.0
    screen_chi2: float = 20.0  # predicted effective chi^2 improvement worth a full refit
    screen_fraction: float = 0.05  # ... and at least this share of the best candidate's predicted improvement
    max_full_fits: int = 4
    min_holdout_improvement: float = 0.02  # a named effect must improve the held-out prediction chi^2 by 2 %
    # ... also when there are no held-out recordings and the held-out part is the last 30 % of each fitted
    # recording? Off: that tail is an extrapolation (a descent's tail lies deeper than anything fitted), so a
    # worse free-run there is not evidence of a fit "to something else"; it is reported, not used to veto
    holdout_veto_on_time_split: bool = False
    # candidate refits also re-estimate the measured start components (else held at the current model's)
    refit_measured_starts: bool = True
    # after the forward selection, drop an earlier effect that the later ones make redundant
    backward_elimination: bool = True
    # re-estimate per-(recording, channel) weights from the current model's own misfit before each round
    # (maximum likelihood with unknown per-channel misfit variance); off by default: it down-weights exactly
    # the channels where a missing effect shows (with it on, current, linear damping and CG offset failed)
    reweight_channels: bool = False
    # held-out channels whose baseline prediction RMS error exceeds this many prediction sigmas (noise and the
    # spread that the start estimate's uncertainty gives the prediction: fit.holdout_predictions' spread_of)
    misfit_sigma: float = 3.0
    # an accepted model whose refit stopped at the iteration limit is refitted on (up to polish_max_iter
    # iterations) before it becomes the next round's reference
    polish_accepted: bool = True
    polish_max_iter: int = 20
    # every round that refits candidates from the measured start states also refits the model without a new
    # effect from there (the null candidate); the candidates must beat the better of it and the current model
    null_refit: bool = True
    # the baseline is fitted from the measured starts and from starts pre-estimated on each recording's first
    # seconds (fit.estimate_starts), the better kept
    window_starts: bool = True
    # a candidate's starts race (0: off): from race_after iterations on, one whose chi^2 is still race_factor x
    # the best of them, or whose effect parameters are within race_same (relative) of a better one's, stops there
    race_after: int = 4
    race_factor: float = 1.5
    race_same: float = 0.05
    # for the two best-screened candidates, the refitted starts (the best-screened and its rival) are also
    # refitted from the measured start states: of how many of them (1: the best-screened start's only)
    fresh_variants: int = 2
    propose_terms: bool = True  # search free-form force terms when a residual stays unexplained (_src/terms.py)


@dataclass
class _Model:
    space: ParamSpace
    problem: Problem
    result: LMResult
    effects: list[str]

    @property
    def ssr(self) -> float:
        return 2.0 * self.result.cost

    def coefficients_effects(self) -> tuple[Coefficients, Effects]:
        c, e, _, _ = self.space.build(self.result.x, -1)
        return c, e

    def values(self) -> dict[str, float]:
        return self.space.values(self.result.x)

    @property
    def n_free(self) -> int:
        return int(self.result.free.sum())


@dataclass
class Diagnosis:
    """Outcome of :func:`diagnose` (``as_dict`` is the diagnosis.json content)."""

    effects: list[dict[str, Any]]
    rejected: list[dict[str, Any]]
    undecided: list[dict[str, Any]]
    unexplained: list[dict[str, Any]]
    mismatch: dict[str, Any]
    fit: dict[str, Any]
    coefficients: Coefficients
    fitted_effects: Effects
    baseline_coefficients: Coefficients
    rounds: list[dict[str, Any]] = field(default_factory=list)
    wall_time_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    proposed: list[dict[str, Any]] = field(default_factory=list)  # terms beyond the library (_src/terms.py)
    # for the report (not in the JSON)
    _plots: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def named(self) -> list[str]:
        return [e["name"] for e in self.effects]

    @property
    def headline(self) -> str:
        """The one-line summary (:func:`headline`)."""
        return headline(self.fit, self.effects, self.unexplained, getattr(self, "proposed", []))

    def as_dict(self) -> dict[str, Any]:
        return {
            "schema": 1,
            "headline": self.headline,
            "effects": self.effects,
            "rejected": self.rejected,
            "undecided": self.undecided,
            "unexplained": self.unexplained,
            "proposed": self.proposed,
            "mismatch": self.mismatch,
            "fit": self.fit,
            "model": {"coefficients": self.coefficients.as_dict(), "effects": self.fitted_effects.as_dict(),
                      "baseline_coefficients": self.baseline_coefficients.as_dict()},
            "rounds": self.rounds,
            "notes": self.notes,
            "wall_time_s": self.wall_time_s,
        }

    def write(self, out_dir: str | Path, *, report: bool = True) -> Path:
        out = Path(out_dir)
        path = out / "diagnosis.json"
        atomic_write_text(path, json.dumps(_jsonable(self.as_dict()), indent=2) + "\n")
        if report:
            from .report import write_report

            write_report(self, out)
        return path


WORSE_FACTOR = 1.1  # a held-out channel whose NRMSE grows by more than 10 % counts as worse


def holdout_changes(fit_section: dict[str, Any]) -> tuple[list[tuple[str, str, float]], list[tuple[str, str, float]]]:
    """(worse, better): held-out (recording, channel, NRMSE after / before) beyond :data:`WORSE_FACTOR` either
    way, worst (best) first."""
    worse, better = [], []
    b, a = fit_section.get("before", {}).get("holdout_nrmse", {}), fit_section.get("after", {}).get("holdout_nrmse", {})
    for rn, d in b.items():
        for c, vb in d.items():
            va = a.get(rn, {}).get(c)
            if vb is None or va is None or not (math.isfinite(vb) and math.isfinite(va)) or vb <= 0:
                continue
            q = va / vb
            if q > WORSE_FACTOR:
                worse.append((rn, c, q))
            elif q < 1 / WORSE_FACTOR:
                better.append((rn, c, q))
    return sorted(worse, key=lambda t: -t[2]), sorted(better, key=lambda t: t[2])


def headline(fit_section: dict[str, Any], effects: Sequence[dict[str, Any]], unexplained: Sequence[dict[str, Any]],
             proposed: Sequence[dict[str, Any]] = ()) -> str:
    """One line that cannot contradict the held-out table: a held-out channel that gets worse is said first
    (with its factor), then what was named, then the held-out criterion in words ("down"/"UP")."""
    worse, better = holdout_changes(fit_section)
    parts = []
    if worse:
        shown = ", ".join(f"{c} on {rn} {q:.1f}x" for rn, c, q in worse[:3]) + (" ..." if len(worse) > 3 else "")
        parts.append(f"HELD-OUT ERROR WORSENS on {len(worse)} channel(s) ({shown} the baseline's NRMSE)")
    names = [e["name"] for e in effects]
    parts.append("named: " + ", ".join(names) if names else "no effect named")
    if proposed:
        parts.append("proposed term(s): " + ", ".join(str(p.get("term")) for p in proposed))
    if unexplained:
        parts.append("unexplained: " + ", ".join(f"{u['dof']} ({u['channel']})" for u in unexplained))
    sm = fit_section.get("holdout_nrmse_summary") or {}
    red = sm.get("reduction")
    if red is not None:
        word = "down" if red >= 0 else "UP"
        parts.append(f"held-out NRMSE {word} {abs(red):.0%} over {len(sm.get('channels', []))} "
                     f"{'misfit ' if sm.get('basis') == 'misfit channels' else ''}channel(s)"
                     + (f"; better on {len(better)}, worse on {len(worse)}" if worse else ""))
    return "; ".join(parts)


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    return o


def load_fitted_vehicle(
    path: str | Path | dict[str, Any], vehicle: Vehicle | None = None
) -> tuple[Coefficients, Effects]:
    """(Coefficients, Effects) of a diagnosis.json, ready for ``Simulator(coefficients=..., effects=...)``."""
    d = path if isinstance(path, dict) else json.loads(Path(path).read_text(encoding="utf-8"))
    try:
        model = d["model"]
        coef = Coefficients(**{k: float(v) for k, v in model["coefficients"].items()})
        eff = effects_from_json(model["effects"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{path if not isinstance(path, dict) else 'diagnosis'}: not a diagnosis.json "
                         f"(missing {exc})") from None
    return coef, eff


# ---------------------------------------------------------------------- building parameter spaces
def _space(
    coef_names: Sequence[str],
    coefs: Coefficients,
    prior: Coefficients,
    effect_values: dict[str, float],
    ev: Evaluator,
    recs: Sequence[int],
    init_values: dict[int, np.ndarray],
    z_max: float | None,
    free_initial: bool | None,
) -> ParamSpace:
    defs: list[ParamDef] = [coefficient_param(n, prior, float(getattr(coefs, n))) for n in coef_names]
    defs += [effect_param(n, v, z_max=z_max) for n, v in effect_values.items()]
    for d in init_defs(ev, recs, free_initial):
        if d.rec in init_values:  # start from the current estimate; the prior stays the measurement
            d = with_start(d, float(init_values[d.rec][INIT_STATE.index(d.key)]))
        defs.append(d)
    return ParamSpace(defs, coefs, Effects())


def _candidate_free(sp: ParamSpace, crit: Criteria) -> np.ndarray | None:
    """Which parameters a candidate's refit frees: all, or (``crit.refit_measured_starts`` False) all but the
    measured start components, held at the current model's estimates (a measurement pins them to its noise
    level whatever the model: they cost a simulation per recording each and move by a fraction of it)."""
    if crit.refit_measured_starts:
        return None
    return np.array([not (d.kind == "init" and d.prior is not None and d.prior_sigma is not None
                          and d.prior_sigma != WEAK_START_PRIOR.get(d.key)) for d in sp.defs])


def _refit_on(m: _Model, max_iter: int, tag: object = None) -> Any:
    """The LM generator refitting ``m`` on from its estimate (same free parameters), up to ``max_iter``."""
    return levenberg_marquardt(m.problem, m.result.x, free=m.result.free, prune=False, max_iter=max_iter,
                               min_sensitivity=0.3, tag=tag)


def _refitted(m: _Model, res: LMResult, strictly: bool = False) -> _Model:
    """``m`` with the result of :func:`_refit_on` if that fitted better (``strictly``: lower chi^2, else not
    higher), else ``m`` itself; the parameters ``m`` found insensitive stay reported."""
    if not res.success or (2.0 * res.cost >= m.ssr if strictly else 2.0 * res.cost > m.ssr):
        return m
    res.insensitive = sorted(set(res.insensitive) | set(m.result.insensitive))
    return _Model(m.space, m.problem, res, m.effects)


def _polished(ev: Evaluator, m: _Model, max_iter: int) -> _Model:
    """``m`` refitted on from its optimum estimate (same free parameters) until converged or ``max_iter``."""
    return _refitted(m, run_one(ev, _refit_on(m, max_iter)))


def _holdout_chi2(ev: Evaluator, idx: Sequence[int], models: Sequence[tuple[Coefficients, Effects]],
                  windows: dict[int, tuple[float, float]]) -> list[dict[tuple[int, str], tuple[float, int]] | None]:
    """Held-out prediction chi^2 (noise units) of each model per (recording, channel) block, as
    (chi^2, samples) (:func:`fit.holdout_predictions`: windows of the held-out recordings, each from its start
    estimated under that model), all in one batch; None for a model whose prediction diverged."""
    preds = holdout_predictions(ev, idx, models, windows)
    out: list[dict[tuple[int, str], tuple[float, int]] | None] = []
    for k in range(len(models)):
        blocks: dict[tuple[int, str], tuple[float, int]] | None = {}
        for i in idx:
            s = preds[k][i]
            if s is None:
                blocks = None
                break
            p = ev.recs[i]
            sel = np.ones(len(p.t), bool)
            if i in windows:
                sel = (p.t >= windows[i][0]) & (p.t <= windows[i][1])
            for c in p.channels:
                q = STATE_INDEX[c]
                m = sel & np.isfinite(p.y[:, q]) & np.isfinite(s[:, q])
                e = s[m, q] - p.y[m, q]
                if c in ("phi", "theta", "psi"):
                    e = wrap(e)
                blocks[(i, c)] = (float(np.sum((e / p.sigma[c]) ** 2)), int(m.sum()))  # type: ignore[index]
        out.append(blocks)
    return out


def holdout_total(blocks: dict[tuple[int, str], tuple[float, int]] | None) -> float:
    """The summed held-out chi^2 of :func:`_holdout_chi2`'s blocks (inf: diverged)."""
    return math.inf if blocks is None else float(sum(v for v, _ in blocks.values()))


def holdout_improvement(before: dict[tuple[int, str], tuple[float, int]] | None,
                        after: dict[tuple[int, str], tuple[float, int]] | None) -> float:
    """How much a model improves the held-out prediction over another: 1 - the geometric mean over the
    (recording, channel) blocks of (chi^2_after + n) / (chi^2_before + n) (n samples: a block at the noise level
    has chi^2 ~ n, so it counts as about unchanged rather than as a noisy ratio). Each block has one vote: one
    channel neither model can predict (here the yaw of an open-loop unstable vehicle, hundreds of sigma off in
    both) cannot outweigh the channels an effect acts on, as it does in a plain sum. -inf: ``after`` diverged."""
    if after is None:
        return -math.inf
    if before is None:
        return 1.0
    logs = [math.log((after[b][0] + after[b][1]) / (before[b][0] + before[b][1]))
            for b in before if b in after and before[b][1] > 0]
    return 1.0 - math.exp(float(np.mean(logs))) if logs else 0.0


def _reweighted(m: _Model) -> _Model:
    """The same fit with per-channel weights re-estimated from its own residuals (no new simulation)."""
    if m.result.r is None:
        return m
    r_u = m.result.r / m.problem.w
    prob = Problem(m.problem.ev, m.space, m.problem.recs, anchor=m.problem.anchor)
    prob.set_block_weights(m.problem.block_weights(r_u))
    r = r_u * prob.w
    J = None if m.result.J is None else m.result.J / m.problem.w[:, None] * prob.w[:, None]
    res = LMResult(m.result.x, 0.5 * float(r @ r), r, J, m.result.free, m.result.insensitive, m.result.n_iter,
                   m.result.success, m.result.message, m.result.tag)
    return _Model(m.space, prob, res, m.effects)


def _effect_values(model: _Model) -> dict[str, float]:
    return {k: v for k, v in model.values().items() if "." in k and not k.startswith("init.")}


def _stats(cur: _Model, cand: _Model, name: str, crit: Criteria) -> dict[str, Any]:
    """F-test, BIC and materiality of a candidate against the current model.

    Every (recording, channel) block's chi^2 is discounted by its own effective-sample factor n_eff / n
    (lag-1 autocorrelation of the candidate's residuals there), so a channel the model cannot follow (highly
    autocorrelated residuals) does not dilute the evidence another channel gives.
    """
    n = cand.problem.n
    sp = cand.space
    idx = [i for i, d in enumerate(sp.defs) if d.kind == "effect" and d.effect == name and cand.result.free[i]]
    k = max(len(idx), 1)
    p_c = cand.n_free
    r0, r1 = cur.result.r, cand.result.r
    ssr0 = ssr1 = n_eff = 0.0
    d_raw = cur.ssr - cand.ssr
    if r0 is not None and r1 is not None:
        for b in cand.problem.blocks:
            e0, e1 = r0[b.rows], r1[b.rows]
            m = len(e1)
            if m < 4:
                f = 1.0
            else:
                c = e1 - e1.mean()
                den = float(c @ c)
                rho = min(max(float(c[1:] @ c[:-1]) / den if den > 0 else 0.0, 0.0), 0.999)
                f = max(1.0 / m, (1 - rho) / (1 + rho))
            ssr0 += f * float(e0 @ e0)
            ssr1 += f * float(e1 @ e1)
            n_eff += f * m
    d_ssr = ssr0 - ssr1
    s2 = ssr1 / max(n_eff - p_c, 1.0)
    f_eff = (d_ssr / k) / s2 if s2 > 0 else 0.0
    pval = float(scipy.stats.f.sf(f_eff, k, max(n_eff - p_c, 1.0))) if d_ssr > 0 else 1.0
    dbic = n_eff * math.log(max(ssr0, 1e-300) / max(ssr1, 1e-300)) - k * math.log(max(n_eff, 2.0))
    # materiality on the unweighted residuals (noise units): share of the current misfit removed
    if r0 is not None and r1 is not None:
        u0 = float(np.sum((r0 / cur.problem.w) ** 2))
        u1 = float(np.sum((r1 / cand.problem.w) ** 2))
    else:
        u0, u1 = cur.ssr, cand.ssr
    excess = u0 - (n - cur.n_free)
    frac = (u0 - u1) / excess if excess > 0 else 0.0
    return {
        "delta_chi2_noise_units": u0 - u1,
        "delta_chi2": d_raw, "chi2_before": cur.ssr, "chi2_after": cand.ssr, "n_residuals": n, "n_effective": n_eff,
        "delta_chi2_effective": d_ssr, "k": len(idx), "F": f_eff, "p_value": pval, "delta_bic": dbic,
        "fraction_of_misfit_explained": frac,
        "significant": bool(pval < crit.alpha and dbic > crit.min_delta_bic and d_raw > 0),
    }


def _material(st: Mapping[str, Any], crit: Criteria) -> bool:
    """The practical-significance half of the acceptance test on :func:`_stats`: the candidate removes at least
    ``min_fraction`` of the current model's excess misfit and ``min_chi2_per_sample`` of the noise variance per
    residual."""
    return bool(st["fraction_of_misfit_explained"] >= crit.min_fraction
                and st["delta_chi2_noise_units"] >= crit.min_chi2_per_sample * st["n_residuals"])


def _candidate_summary(cand: _Model, name: str) -> tuple[dict[str, float], dict[str, float | None], list[str], bool,
                                                         list[str], list[str]]:
    est, _, _, warns, _, _ = summarize(cand.problem, cand.result)
    params: dict[str, float] = {}
    ci: dict[str, float | None] = {}
    significant: list[str] = []
    excluded = False
    neutral = effect_neutral(name, cand.problem.ev.vehicle.thruster_names)  # this vehicle's parameters
    for k in neutral:
        full = f"{name}.{k}"
        if full in est:
            e = est[full]
            params[k] = e.value
            ci[k] = e.ci if (e.fitted and math.isfinite(e.ci)) else None
            if e.fitted and full not in LOCATORS and math.isfinite(e.ci) and abs(e.value - neutral[k]) > e.ci:
                significant.append(k)
                excluded = True
        else:
            params[k] = neutral[k]
            ci[k] = None
    mine = [w for w in warns if w.startswith(name + ".")]
    # a parameter at a bound that is its neutral value (a damping term at 0) is simply not used by the fit; only a
    # parameter pushed to a non-neutral bound of its physical range signals a misfit of another kind
    at_bound = [k for k in neutral if f"{name}.{k}" in est and est[f"{name}.{k}"].at_bound
                and not (k in neutral and abs(est[f"{name}.{k}"].value - neutral[k]) <= 1e-9 * max(1.0, abs(neutral[k]))
                         + 1e-12)]
    return params, ci, significant, excluded, mine, at_bound


# ---------------------------------------------------------------------- mismatch location
def _locate(ev: Evaluator, model: _Model, states: dict[int, np.ndarray | None], window: float = 10.0) -> dict[str, Any]:
    prob, r = model.problem, model.result.r
    if r is None:
        return {}
    per_channel: dict[str, list[float]] = {}
    per_block = []
    for b in prob.blocks:
        e = r[b.rows]
        per_channel.setdefault(b.channel, [0.0, 0.0])
        per_channel[b.channel][0] += float(e @ e)
        per_channel[b.channel][1] += len(e)
        per_block.append((float(e @ e) - len(e), b))
    ratio = {c: v[0] / max(v[1], 1) for c, v in per_channel.items()}
    ch = max(ratio, key=lambda c: ratio[c])
    blocks = [(x, b) for x, b in per_block if b.channel == ch]
    _, bb = max(blocks, key=lambda t: t[0])
    p = ev.recs[bb.rec]
    e = r[bb.rows]
    tt = p.t[bb.samples]
    best = (-1.0, 0.0, float(tt[-1]))
    step = max(window / 4, 1.0)
    for a in np.arange(tt[0], max(tt[-1] - window, tt[0]) + 1e-9, step):
        m = (tt >= a) & (tt <= a + window)
        if m.sum() < 3:
            continue
        v = float(np.mean(e[m] ** 2))
        if v > best[0]:
            best = (v, float(a), float(min(a + window, tt[-1])))
    sigma = p.sigma[ch]
    m = (tt >= best[1]) & (tt <= best[2])
    size = float(np.sqrt(np.mean(e[m] ** 2))) * sigma
    # regimes over all recordings, for this channel
    feats: dict[str, list[np.ndarray]] = {}
    vals: list[np.ndarray] = []
    for b in prob.blocks:
        if b.channel != ch or states.get(b.rec) is None:
            continue
        s = states[b.rec][b.samples]  # type: ignore[index]
        cmd = ev.recs[b.rec].cmd[b.samples]
        vals.append(r[b.rows] ** 2)
        feats.setdefault("deep", []).append(s[:, STATE_INDEX["z"]])
        feats.setdefault("fast", []).append(np.abs(s[:, STATE_INDEX["u"]]))
        feats.setdefault("turning", []).append(np.abs(s[:, STATE_INDEX["r"]]))
        feats.setdefault("astern", []).append((cmd < 0).any(axis=1).astype(float))
        feats.setdefault("thrusting", []).append((cmd != 0).any(axis=1).astype(float))
    regime: dict[str, Any] = {}
    if vals:
        v_all = np.concatenate(vals)
        descr = {
            "deep": ("deeper than {:.2f} m", "shallower than {:.2f} m"),
            "fast": ("faster than {:.2f} m/s", "slower than {:.2f} m/s"),
            "turning": ("turning faster than {:.1f} deg/s", "turning slower than {:.1f} deg/s"),
            "astern": ("with a thruster astern", "with no thruster astern"),
            "thrusting": ("with thrust on", "with all thrusters off"),
        }
        table: dict[str, dict[str, Any]] = {}
        for k, lst in feats.items():
            f = np.concatenate(lst)
            thr = 0.5 if k in ("astern", "thrusting") else float(np.median(f))
            hi, lo = f > thr, f <= thr
            if hi.sum() < 10 or lo.sum() < 10:
                continue
            a, bq = float(np.mean(v_all[hi])), float(np.mean(v_all[lo]))
            shown = math.degrees(thr) if k == "turning" else thr
            above_w, below_w = descr[k][0].format(shown), descr[k][1].format(shown)
            if k in ("fast", "turning") and abs(shown) < (0.005 if k == "fast" else 0.05):
                # a threshold that prints as zero: say what it means ("faster than 0.00 m/s" reads as nonsense)
                above_w, below_w = ("moving", "at rest") if k == "fast" else ("turning", "not turning")
            table[k] = {"threshold": thr, "above": above_w, "below": below_w,
                        "chi2_per_sample_above": a, "chi2_per_sample_below": bq}
        if table:
            k = max(table, key=lambda q: max(table[q]["chi2_per_sample_above"], table[q]["chi2_per_sample_below"])
                    / max(min(table[q]["chi2_per_sample_above"], table[q]["chi2_per_sample_below"]), 1e-9))
            t = table[k]
            where = t["above"] if t["chi2_per_sample_above"] >= t["chi2_per_sample_below"] else t["below"]
            ratio_r = max(t["chi2_per_sample_above"], t["chi2_per_sample_below"]) / max(
                min(t["chi2_per_sample_above"], t["chi2_per_sample_below"]), 1e-9)
            regime = {"worst": f"{where} (misfit {ratio_r:.1f}x the opposite regime)", "table": table}
    sc = display_scale(ch)
    return {
        "recording": p.name, "channel": ch, "dof": DOF[ch], "t_start": best[1], "t_end": best[2],
        "size": size, "size_display": f"{size * sc:.3g} {UNIT[ch]} RMS", "size_sigma": size / sigma,
        "chi2_per_sample": {c: ratio[c] for c in sorted(ratio, key=lambda c: -ratio[c])},
        "regime": regime,
    }


# ---------------------------------------------------------------------- unexplained residuals
_PAIRS = (("T_port", "T_stbd", "+"), ("T_port", "T_stbd", "-"), ("T_fore", "T_aft", "+"), ("T_aft", "T_fore", "-"))


def _features(s: np.ndarray, cmd: np.ndarray, columns: Sequence[str] = THRUST_COLUMNS) -> dict[str, np.ndarray]:
    """What a residual may follow: states, products, and the thrust commands (one per thruster, ``columns`` =
    the recording's ``T_<name>``; sums and differences of the port/stbd and fore/aft pairs where there are)."""
    if cmd.shape[1] != len(columns):
        raise ValueError(f"{cmd.shape[1]} thrust commands for the columns {list(columns)}")
    u, w, r = s[:, STATE_INDEX["u"]], s[:, STATE_INDEX["w"]], s[:, STATE_INDEX["r"]]
    out = {
        "u": u, "u|u|": u * np.abs(u), "|u|": np.abs(u), "w": w, "w|w|": w * np.abs(w), "v": s[:, STATE_INDEX["v"]],
        "q": s[:, STATE_INDEX["q"]], "r": r, "|r|": np.abs(r), "u*r": u * r, "u*w": u * w,
        "depth z": s[:, STATE_INDEX["z"]], "theta": s[:, STATE_INDEX["theta"]], "phi": s[:, STATE_INDEX["phi"]],
    }
    col = {c: cmd[:, j] for j, c in enumerate(columns)}
    out.update(col)
    for a, b, op in _PAIRS:
        if a in col and b in col:
            out[f"{a}{op}{b}"] = col[a] + col[b] if op == "+" else col[a] - col[b]
    out["astern (any thrust < 0)"] = (cmd < 0).any(axis=1).astype(float)
    out["sin(psi)"], out["cos(psi)"] = np.sin(s[:, STATE_INDEX["psi"]]), np.cos(s[:, STATE_INDEX["psi"]])
    return out


def correlates(ys: Sequence[np.ndarray], fs: Sequence[dict[str, np.ndarray]]) -> list[tuple[str, float]]:
    """Correlation of a residual (pieces ``ys``, one per recording) with each signal of ``fs`` (the same pieces'
    :func:`_features`), strongest first; signals with < 10 finite pairs or no variation are left out."""
    y = np.concatenate(ys)
    corr = {}
    for k in fs[0]:
        x = np.concatenate([f[k] for f in fs])
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() < 10 or np.std(x[ok]) < 1e-12 or np.std(y[ok]) < 1e-15:
            continue
        corr[k] = float(np.corrcoef(x[ok], y[ok])[0, 1])
    return sorted(corr.items(), key=lambda kv: -abs(kv[1]))


def _unexplained(ev: Evaluator, model: _Model, free: dict[int, np.ndarray | None], crit: Criteria) -> list[dict]:
    prob, r = model.problem, model.result.r
    if r is None:
        return []
    r = r / prob.w
    out = []
    chans = sorted({b.channel for b in prob.blocks})
    for ch in chans:
        bl = [b for b in prob.blocks if b.channel == ch]
        ssr = sum(float(r[b.rows] @ r[b.rows]) for b in bl)
        n = sum(len(r[b.rows]) for b in bl)
        # effective samples of this channel
        n_eff = 0.0
        for b in bl:
            e = r[b.rows] - r[b.rows].mean()
            den = float(e @ e)
            rho = float(e[1:] @ e[:-1]) / den if den > 0 and len(e) > 3 else 0.0
            rho = min(max(rho, 0.0), 0.999)
            n_eff += max(1.0, len(e) * (1 - rho) / (1 + rho))
        ratio = ssr / max(n, 1)
        z = (ratio - 1.0) * math.sqrt(n_eff / 2.0)
        if ratio < crit.unexplained_ratio or z < crit.unexplained_z:
            continue
        # what does the (free-run) residual follow?
        ys, fs = [], []
        for b in bl:
            s = free.get(b.rec)
            if s is None:
                continue
            p = ev.recs[b.rec]
            i = STATE_INDEX[ch]
            m = b.samples
            res = s[m, i] - p.y[m, i]
            if ch in ("phi", "theta", "psi"):
                res = wrap(res)
            if ch in INTEGRATING:
                res = smooth_derivative(p.t[m], res, 1.0)
            ys.append(res)
            fs.append(_features(s[m], p.cmd[m], p.rec.thrust_columns))
        if not ys:
            continue
        corr = dict(correlates(ys, fs))
        top = list(corr)[:4]
        sig = np.mean([ev.recs[b.rec].sigma[ch] for b in bl])
        rms = math.sqrt(ratio) * sig
        sc = display_scale(ch)
        what = "rate of the " if ch in INTEGRATING else ""
        follows = ", ".join(f"{k} (r = {corr[k]:+.2f})" for k in top)
        out.append({
            "dof": DOF[ch], "channel": ch, "chi2_per_sample": ratio, "z": z,
            "size": rms, "size_display": f"{rms * sc:.3g} {UNIT[ch]} RMS",
            "correlates": {k: corr[k] for k in top},
            "description": (f"an unexplained {DOF[ch]} misfit in {ch} ({ratio:.2f}x the noise variance) that no "
                            f"candidate effect removes; the {what}residual follows {follows}"),
        })
    return out


# ---------------------------------------------------------------------- separating maneuver
def _separating_maneuver(a: tuple[Coefficients, Effects], b: tuple[Coefficients, Effects], channels: Sequence[str],
                         vehicle: Vehicle) -> dict[str, Any]:
    from .synth import MANEUVERS, ManeuverError, check_maneuver, simulate_maneuvers

    mans = []
    for f in MANEUVERS.values():  # those this vehicle can fly (synth.check_maneuver: e.g. no depth_steps on a ROV)
        m = f(None)
        try:
            check_maneuver(m, vehicle)
        except ManeuverError:
            continue
        mans.append(m)
    if not mans:
        return {"maneuver": None, "description": f"none of the synth maneuvers can be flown by {vehicle.name}",
                "predicted_rms_difference_sigma": {}}
    sa = simulate_maneuvers(mans, coefficients=a[0], effects=a[1], vehicle=vehicle, rate=10, dt=0.01)
    sb = simulate_maneuvers(mans, coefficients=b[0], effects=b[1], vehicle=vehicle, rate=10, dt=0.01)
    score = []
    for m, (_, x, _), (_, y, _) in zip(mans, sa, sb, strict=True):
        d = {}
        for c in channels:
            i = STATE_INDEX[c]
            e = x[:, i] - y[:, i]
            if c in ("phi", "theta", "psi"):
                e = wrap(e)
            d[c] = float(np.sqrt(np.mean(e**2)) / DEFAULT_NOISE[c])
        score.append((max(d.values()) if d else 0.0, m, d))
    best = max(score, key=lambda t: t[0])
    return {"maneuver": best[1].name, "description": best[1].description,
            "predicted_rms_difference_sigma": best[2]}


# ---------------------------------------------------------------------- screening (linearised score test)
def _screen(problem: Problem, current: _Model, cand: str) -> Any:
    """Predicted chi^2 after adding a candidate, from one batched Jacobian of its own parameters at its start
    and the current fit's Jacobian for everything else (a bounded Gauss-Newton step, :func:`lsq_linear`)."""
    from scipy.optimize import lsq_linear

    sp = problem.space
    x = np.zeros(len(sp))
    (r,) = yield from problem.residuals_at([x])
    if r is None:
        return math.inf, None
    own = np.array([i for i, d in enumerate(sp.defs) if d.kind == "effect" and d.effect == cand])
    J = yield from problem.jacobian(x, r, own)
    old_names = current.space.names
    for i, d in enumerate(sp.defs):
        if i in own or d.name not in old_names or current.result.J is None:
            continue
        j = old_names.index(d.name)
        # same parameter, possibly another normalisation: d r / d x_new = d r / d x_old * scale_new / scale_old
        J[:, i] = current.result.J[:, j] * sp.scale[i] / current.space.scale[j]
    cols = np.flatnonzero(np.any(J != 0, axis=0))
    if cols.size == 0:
        return float(r @ r), r
    sol = lsq_linear(J[:, cols], -r, bounds=(sp.lower[cols], sp.upper[cols]), method="trf", lsmr_tol="auto")
    pred = r + J[:, cols] @ sol.x
    return float(pred @ pred), pred


def _block_factors(problem: Problem, r: np.ndarray) -> dict[int, float]:
    """Effective-sample factor n_eff / n of every (recording, channel) block (lag-1 autocorrelation of r)."""
    out = {}
    for k, b in enumerate(problem.blocks):
        e = r[b.rows]
        m = len(e)
        if m < 4:
            out[k] = 1.0
            continue
        c = e - e.mean()
        den = float(c @ c)
        rho = min(max(float(c[1:] @ c[:-1]) / den if den > 0 else 0.0, 0.0), 0.999)
        out[k] = max(1.0 / m, (1 - rho) / (1 + rho))
    return out


def _effective_gain(current: _Model, pred: np.ndarray | None) -> float:
    """Predicted chi^2 improvement in effective units, each block discounted by the autocorrelation of its
    predicted residual and the whole divided by the effective residual variance: the statistic of the
    acceptance F-test (:func:`_stats`), evaluated on the linearised prediction."""
    r0 = current.result.r
    if pred is None or r0 is None or len(pred) != len(r0):
        return -math.inf
    f = _block_factors(current.problem, pred)  # as in _stats: the autocorrelation left after the refit
    d = s0 = ne = 0.0
    for k, b in enumerate(current.problem.blocks):
        e0, e1 = r0[b.rows], pred[b.rows]
        d += f[k] * (float(e0 @ e0) - float(e1 @ e1))
        s0 += f[k] * float(e0 @ e0)
        ne += f[k] * len(e0)
    s2 = s0 / max(ne - current.n_free, 1.0)
    return d / s2 if s2 > 0 else 0.0


# ---------------------------------------------------------------------- the public function
def _round_entry(name: str, ev: Mapping[str, Any]) -> str:
    """One candidate in a round's progress line: its chi^2 reduction (``*`` accepted) or that it was screened out."""
    st = ev["stats"]
    if st.get("screened_out"):
        return f"{name} screened out"
    return f"{name} dchi2={st.get('delta_chi2', math.nan):.0f}{'*' if ev['accept'] else ''}"


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _one_blas_thread(fn: Callable[_P, _R]) -> Callable[_P, _R]:
    """Run ``fn`` with one BLAS thread: the diagnosis's least squares (some 10^4 x 50) gain nothing from more, and
    BLAS threads spinning beside the simulation took 5-7x the CPU on lstsq and svd on a loaded 2-core machine
    (measured: 26 s against 3.9 s in one diagnosis)."""

    @functools.wraps(fn)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return wrapper


@_one_blas_thread
def diagnose(
    recordings: Sequence[Recording | str | Path],
    *,
    holdout: Sequence[Recording | str | Path] | None = None,
    out_dir: str | Path | None = None,
    coefficients: str | Coefficients = "final",
    vehicle: Vehicle | None = None,
    candidates: Sequence[str] = CANDIDATES,
    params: Sequence[str] | None = None,
    max_effects: int = 3,
    segment: float | None = 20.0,
    dt: float | None = None,
    max_iter: int = 12,
    criteria: Criteria | None = None,
    report: bool = True,
    factory: SimulatorFactory | None = None,
    verbose: bool = False,
) -> Diagnosis:
    """Diagnose what physics the model lacks (see the module docstring); writes ``out_dir`` if given."""
    t_start = time.perf_counter()
    crit = criteria or Criteria()
    vehicle = vehicle if vehicle is not None else load_vehicle()
    base = vehicle.coefficients(coefficients) if isinstance(coefficients, str) else coefficients
    unknown = [c for c in candidates if c not in EFFECT_PARAMETERS]
    if unknown:
        raise KeyError(f"unknown candidate effect(s) {unknown}; known: {list(EFFECT_PARAMETERS)}")
    recs = load_recordings(recordings, vehicle)
    dt = 0.01 if dt is None else float(dt)
    notes: list[str] = []
    if holdout:
        hold = load_recordings(holdout, vehicle)
        fit_prep = [prepare(r, dt, segment=segment) for r in recs]
        hold_prep = [prepare(r, dt, segment=segment) for r in hold]
        windows: dict[int, tuple[float, float]] = {}
    else:
        fit_prep = [prepare(r, dt, segment=segment, t_end=DEFAULT_SPLIT * float(r.t[-1] - r.t[0])) for r in recs]
        hold_prep = [prepare(r, dt, segment=segment) for r in recs]
        notes.append(f"no --holdout given: every recording's first {DEFAULT_SPLIT:.0%} was fitted and the rest "
                     f"held out (the held-out score simulates the whole recording and scores the last "
                     f"{1 - DEFAULT_SPLIT:.0%})")
        windows = {len(fit_prep) + i: (DEFAULT_SPLIT * p.duration, p.duration) for i, p in enumerate(hold_prep)}
    ev = Evaluator(fit_prep + hold_prep, vehicle=vehicle, dt=dt, factory=factory)
    fit_idx = list(range(len(fit_prep)))
    hold_idx = list(range(len(fit_prep), len(fit_prep) + len(hold_prep)))
    zs = np.concatenate([p.y[:, STATE_INDEX["z"]] for p in fit_prep if "z" in p.channels] or [np.zeros(0)])
    zs = zs[np.isfinite(zs)]
    z_max = float(zs.max()) + 1.0 if zs.size else None
    all_thrust = np.concatenate([p.cmd for p in fit_prep])
    channels = sorted({c for p in fit_prep for c in p.channels})

    def log(msg: str) -> None:
        if verbose:
            print(f"[diagnose {time.perf_counter() - t_start:6.1f} s] {msg}", flush=True)

    # 1. baseline ---------------------------------------------------------------------------------------
    if params is None:
        coef_names, selection = select_coefficients(ev, fit_idx, base, Effects())
    else:
        coef_names, selection = list(params), {"selected": list(params), "method": "given"}
    log(f"baseline coefficients: {coef_names}")
    # every recording's start, fitted with the rest, from two starting points: its measurements (unmeasured
    # components at rest), and a free-run fit of the start alone to its first START_WINDOW s under the prior
    # coefficients (fit.estimate_starts); the better fit is the baseline, and its starting point is where the
    # candidates' fresh starts begin. Measured on a clean campaign ("real" channels): from the measurements the
    # fit drove the surge run's unmeasured roll to 0.6 rad and roll rate to -2 rad/s (its bound) in its first
    # steps and stopped there at chi^2/N 301 (heading 4698 per sample), and every effect then "explained" the
    # difference; from the window estimates it converged in 9 iterations to chi^2/N 0.998 with every
    # coefficient within 0.3 % of the truth
    win0 = estimate_starts(ev, fit_idx, [(base, Effects())])[0] if crit.window_starts else {}
    tries0: list[dict[int, np.ndarray]] = [{}] + ([win0] if win0 else [])
    spaces0 = [_space(coef_names, base, base, {}, ev, fit_idx, iv, z_max, None) for iv in tries0]
    probs0 = [Problem(ev, sp, fit_idx) for sp in spaces0]
    fits0 = run_concurrently(ev, [levenberg_marquardt(pr, np.zeros(len(sp)), max_iter=25, min_sensitivity=0.3)
                                  for sp, pr in zip(spaces0, probs0, strict=True)])
    ok0 = [k for k, r in enumerate(fits0) if r.success]
    if not ok0:
        raise RuntimeError(f"baseline fit failed: {fits0[0].message}")
    k0 = min(ok0, key=lambda k: fits0[k].cost)
    space0, prob0, res0, fresh_init = spaces0[k0], probs0[k0], fits0[k0], tries0[k0]
    baseline = _Model(space0, prob0, res0, [])
    log("baseline chi2/N = " + ", ".join(
        f"{2.0 * r.cost / pr.n:.3f} ({r.n_iter} it., {r.message}) from the {w} starts"
        for r, pr, w in zip(fits0, probs0, ("measured", "window-estimated"), strict=False))
        + f": the {('measured', 'window-estimated')[k0]} kept")
    c0, e0 = baseline.coefficients_effects()
    base_states = dict(zip(fit_idx, ev.run(prob0.jobs(res0.x)), strict=True))
    mismatch = _locate(ev, baseline, base_states)

    # 2. candidate effects, greedy forward selection ------------------------------------------------------
    current = baseline
    rounds: list[dict[str, Any]] = []
    accepted: list[dict[str, Any]] = []
    undecided: list[dict[str, Any]] = []
    last_eval: dict[str, dict[str, Any]] = {}
    untestable: dict[str, str] = {}
    dq = [float(np.quantile(zs, q)) for q in (0.1, 0.4, 0.7)] if zs.size and np.ptp(zs) > 0.3 else (
        [float(zs.min()) - 0.5] if zs.size else None)
    veto = bool(holdout) or crit.holdout_veto_on_time_split
    if not veto:
        notes.append("held-out veto not applied: without held-out recordings the held-out part is each recording's "
                     "tail, an extrapolation; the candidates' held-out chi^2 change is reported in their evidence")
    for rnd in range(max_effects):
        fitted_w = current.problem.w
        if crit.reweight_channels:
            current = _reweighted(current)
        # the current model was fitted under other weights than its candidates now are: its optimum is not theirs
        reweighted = not np.array_equal(current.problem.w, fitted_w)
        cur_vals = _effect_values(current)
        # candidates start from the prior coefficients plus the effects accepted so far, not from the
        # baseline's optimum, whose coefficients are distorted by whatever physics it lacks
        cur_coefs = base if not current.effects else current.coefficients_effects()[0]
        init_vals = initial_states(current.space, current.result.x, ev)
        tags = []
        effect_start: list[int] = []  # per tag: which of the effect's starting points
        fresh: list[bool] = []  # per tag: recordings' start states from their measurements, not the current fit's
        for name in candidates:
            if name in current.effects:
                continue
            why = not_testable_reason(name, channels, all_thrust)
            if why:
                untestable[name] = why
                continue
            sts = starts(name, dq, all_thrust, vehicle.thruster_names)
            if not sts:
                untestable[name] = "no informative starting point (the recordings do not excite it)"
                continue
            # every start from the prior coefficients and, while no effect is accepted, also from the current
            # fit's: where the baseline has bent a coefficient to stand in for the missing physics (Xuu for a
            # linear surge damping), the linearised screen from the prior ones is far off (measured: every
            # candidate predicted 100x worse than the baseline, so none was refitted)
            # The start from the prior coefficients also starts every recording's start state afresh from its
            # measurements (unmeasured components at rest): the baseline, lacking the physics, bends the starts of
            # its free runs to stand in for it (measured: a sway speed of -1 m/s and a pitch rate of -2 rad/s at
            # the start of a surge run, at their bounds, under a concealed buoyancy_depth), and a refit from there
            # stays in that basin (chi^2/N 27.9 after 12 iterations against 1.8 from the measured starts)
            coef_starts = [(cur_coefs, fresh_init if not current.effects else init_vals, not current.effects)] + (
                [(current.coefficients_effects()[0], init_vals, False)] if not current.effects else [])
            for si, (ei, start, (cs, iv, is_fresh)) in enumerate((ei, s0, c_i) for ei, s0 in enumerate(sts)
                                                               for c_i in coef_starts):
                sp = _space(coef_names, cs, base, {**cur_vals, **start.values}, ev, fit_idx, iv, z_max, None)
                pr_c = Problem(ev, sp, fit_idx)
                pr_c.w = current.problem.w.copy()
                tags.append((name, si, sp, pr_c))
                effect_start.append(ei)
                fresh.append(is_fresh)
        if not tags:
            break
        # screening: predicted chi^2 of every candidate start, all in one batch
        # (not the starts from the measured start states: linearised at the current fit, the screen cannot rate
        # them; they are refitted beside the best-screened start, below)
        screened_k = [k for k in range(len(tags)) if not fresh[k]]
        screens = dict(zip(screened_k, run_concurrently(ev, [_screen(tags[k][3], current, tags[k][0])
                                                             for k in screened_k]), strict=True))
        preds = [screens[k][0] if k in screens else math.inf for k in range(len(tags))]
        eff_gain_start = [_effective_gain(current, screens[k][1]) if k in screens else -math.inf
                          for k in range(len(tags))]
        pred_best: dict[str, tuple[float, int]] = {}
        for k, ((name, _, _, _), pv) in enumerate(zip(tags, preds, strict=True)):
            if k not in screens:
                continue
            if name not in pred_best or eff_gain_start[k] > eff_gain_start[pred_best[name][1]]:
                pred_best[name] = (pv, k)
        gain = {n: (current.ssr - v[0]) for n, v in pred_best.items()}
        eff_gain = {n: eff_gain_start[v[1]] for n, v in pred_best.items()}
        # ranked and thresholded by the effective prediction (the acceptance test's own statistic)
        top_gain = max(eff_gain.values(), default=0.0)
        # ... and material: an effect must remove min_chi2_per_sample of the noise variance per residual to be
        # accepted; a linearised prediction below half of that is not worth a refit
        min_raw = 0.5 * crit.min_chi2_per_sample * current.problem.n
        chosen = [n for n in sorted(eff_gain, key=lambda q: -eff_gain[q])
                  if eff_gain[n] > crit.screen_chi2 and gain[n] >= min_raw
                  and eff_gain[n] >= crit.screen_fraction * top_gain][: crit.max_full_fits]
        screened = {n: {"predicted_delta_chi2": gain[n], "predicted_delta_chi2_effective": eff_gain[n],
                        "fully_fitted": n in chosen} for n in gain}
        order_g = sorted(gain, key=lambda q: -eff_gain[q])
        log(f"round {rnd + 1}: screening " + ", ".join(f"{n} {gain[n]:.0f} ({eff_gain[n]:.0f} eff)" for n in order_g)
            + f"; full fits: {chosen}")
        gens = []
        fit_tags = []
        # the starts of each candidate race (lm.Race; not the control or the null): from iteration race_after on, a
        # start still race_factor x the best chi^2 of its candidate's starts stops, and so does one whose parameters
        # are within race_same of a better start's of the same candidate (one basin found twice)
        race = Race(after=crit.race_after, factor=crit.race_factor, same=crit.race_same) if crit.race_after else None
        for n in chosen:
            # the best-screened start, and a second one the linearised prediction cannot tell from it (e.g. the
            # two signs of buoyancy_depth at a single depth, where the linear prediction is the same)
            ks = [pred_best[n][1]] + sorted(
                (k for k, (nm, _, _, _) in enumerate(tags) if nm == n and k != pred_best[n][1]
                 and effect_start[k] != effect_start[pred_best[n][1]]
                 and eff_gain_start[k] >= 0.5 * eff_gain[n]), key=lambda k: -eff_gain_start[k])[:1]
            # ... and, for the two best-screened candidates, each chosen start's variant from the measured start
            # states (the first crit.fresh_variants of them): the screen linearises at the current fit and cannot
            # rate a start that far from it, yet the refit from there is the one that leaves the baseline's bent
            # starts (measured above); not only the best-screened start's: measured on a current on the "real"
            # channels, the best-screened direction from the measured start states stopped at chi^2/N 2.83 after
            # 12 iterations, the second one's variant converged to the truth, 0.970, in 10
            if n in chosen[:2]:
                for ke in ks[:crit.fresh_variants]:
                    kf = next((k for k, (nm, _, _, _) in enumerate(tags)
                               if nm == n and fresh[k] and effect_start[k] == effect_start[ke]), None)
                    if kf is not None:
                        ks.append(kf)
            for k in ks:
                name, si, sp, pr = tags[k]
                track = np.array([i for i, d in enumerate(sp.defs) if d.kind == "effect" and d.effect == name], int)
                gens.append(levenberg_marquardt(pr, np.zeros(len(sp)), max_iter=max_iter, min_sensitivity=0.3,
                                                free=_candidate_free(sp, crit), tag=(name, si), race=race,
                                                race_group=name, race_track=track))
                fit_tags.append(tags[k])
        # the control: the current model itself refitted on for as many iterations as the candidates get, when its
        # own fit stopped at the iteration limit; each candidate must beat it, not just the current model (else a
        # candidate wins by iterating further: measured, linear_damping named for 1043 chi^2 after a
        # buoyancy_depth fit left at chi^2/N 1.233 where 1.007 was reachable)
        # (also when the channel weights changed since its fit: measured on a clean campaign, a baseline left at
        # chi^2/N 301 by its unweighted fit, from which every candidate refit under the new weights gained 3.5e6)
        control = bool(gens) and crit.polish_accepted and (
            current.result.message == "maximum number of iterations" or reweighted)
        if control:
            gens.append(_refit_on(current, max_iter, tag="control"))
        # ... and the null candidate: the current model without a new effect, refitted from the same start as the
        # candidates' fresh starts (prior coefficients, the baseline's starting states), with their weights and budget.
        # Without it a candidate wins by leaving a basin the baseline fit was stuck in (measured on a clean
        # campaign: baseline chi^2/N 301 after 25 iterations; thrust_gain, cg_offset and current all 'explained'
        # the same 3.5e6 chi^2, which the model without any effect also reaches from the measured starts)
        # Not while the current model is the baseline itself (its own weights, no effect) with every parameter free:
        # the null is then the baseline's own fit from its own start, cut at max_iter (measured: the same chi^2/N
        # to 4 digits, 2.265 and 2.265, 1.177 and 1.177, or worse where the baseline iterated further: 1.073
        # against 1.057)
        null = None
        if gens and crit.null_refit and any(fresh):  # fresh starts exist only while no effect is accepted
            if current is baseline and crit.refit_measured_starts:
                log(f"round {rnd + 1}: no null refit (it would repeat the baseline's own fit from its own start)")
            else:
                sp_n = _space(coef_names, base, base, dict(cur_vals), ev, fit_idx, fresh_init, z_max, None)
                pr_n = Problem(ev, sp_n, fit_idx)
                pr_n.w = current.problem.w.copy()
                null = (sp_n, pr_n)
                gens.append(levenberg_marquardt(pr_n, np.zeros(len(sp_n)), max_iter=max_iter, min_sensitivity=0.3,
                                                free=_candidate_free(sp_n, crit), tag="null"))
        results = run_concurrently(ev, gens) if gens else []
        res_n = results.pop() if null is not None else None
        if control:
            res_c = results.pop()
            better = _refitted(current, res_c, strictly=True)
            log(f"round {rnd + 1}: control refit of the current model {res_c.n_iter} it. ({res_c.message}): chi2/N "
                f"{current.ssr / current.problem.n:.3f} -> {2.0 * res_c.cost / current.problem.n:.3f}"
                f"{' (kept)' if better is not current else ''}")
            current = better
        if null is not None and res_n is not None:
            kept = res_n.success and 2.0 * res_n.cost < current.ssr
            log(f"round {rnd + 1}: null refit (no new effect, from the fresh start) {res_n.n_iter} it. "
                f"({res_n.message}): chi2/N {2.0 * res_n.cost / current.problem.n:.3f} against the current "
                f"{current.ssr / current.problem.n:.3f}"
                + (" (kept: the reference the candidates must beat)" if kept else ""))
            if kept:
                current = _Model(null[0], null[1], res_n, list(current.effects))
        log(f"round {rnd + 1}: refits " + ", ".join(f"{t[0]}#{t[1]} {r.n_iter} it. ({r.message}, chi2/N "
                                                    f"{2.0 * r.cost / current.problem.n:.3f})"
                                                    for t, r in zip(fit_tags, results, strict=True)))
        tags = fit_tags
        best: dict[str, _Model] = {}
        for (name, _, sp, pr), res in zip(tags, results, strict=True):
            if not res.success:
                continue
            m = _Model(sp, pr, res, current.effects + [name])
            if name not in best or m.ssr < best[name].ssr:
                best[name] = m
        evals: dict[str, dict[str, Any]] = {}
        names_b = list(best)
        h_models = [current.coefficients_effects()] + [best[n].coefficients_effects() for n in names_b]
        hchi = _holdout_chi2(ev, hold_idx, h_models, windows)
        for name, m in best.items():
            st = _stats(current, m, name, crit)
            h0, h1 = hchi[0], hchi[1 + names_b.index(name)]
            st["holdout_chi2_before"], st["holdout_chi2_after"] = holdout_total(h0), holdout_total(h1)
            st["holdout_improvement"] = holdout_improvement(h0, h1)
            params_, ci, sig, excl, warns, at_bound = _candidate_summary(m, name)
            st["ci_excludes_neutral"] = excl
            st["at_bound"] = at_bound
            material = _material(st, crit)
            generalises = st["holdout_improvement"] >= crit.min_holdout_improvement or not veto
            ok = st["significant"] and excl and material and not at_bound and generalises
            reason = None
            if st["significant"] and excl and material and not at_bound and not generalises:
                reason = (f"does not generalise: it changes the held-out prediction chi^2 by "
                          f"{-100 * st['holdout_improvement']:+.0f} % (geometric mean over recording/channel blocks: "
                          f"a fit to something else)")
            elif at_bound:
                reason = (f"implausible: {', '.join(at_bound)} ran to the bound of its physical range (it is "
                          f"absorbing a misfit of another kind)")
            elif not st["significant"]:
                reason = (f"no significant improvement (p = {st['p_value']:.2g}, delta BIC = {st['delta_bic']:.1f})")
            elif not excl:
                reason = "the fitted parameters are not distinguishable from the neutral value (CI includes it)"
            elif st["fraction_of_misfit_explained"] < crit.min_fraction:
                reason = (f"explains only {st['fraction_of_misfit_explained']:.0%} of the remaining misfit "
                          f"(a partial fit to something else)")
            elif not material:
                reason = (f"statistically significant but physically negligible: it removes "
                          f"{st['delta_chi2_noise_units'] / st['n_residuals']:.4f} of the noise variance per residual "
                          f"(< {crit.min_chi2_per_sample})")
            evals[name] = {"model": m, "stats": st, "parameters": params_, "ci": ci, "significant": sig,
                           "accept": ok, "reason": reason, "warnings": warns}
        for n, g in gain.items():
            if n not in evals:
                evals[n] = {"model": None, "stats": {"predicted_delta_chi2": g, "significant": False,
                                                     "predicted_delta_chi2_effective": eff_gain[n],
                                                     "screened_out": True},
                            "parameters": {}, "ci": {}, "significant": [], "accept": False, "warnings": [],
                            "reason": (f"screened out: the linearised refit predicts an effective chi^2 "
                                       f"improvement of {eff_gain[n]:.1f} (raw {g:.1f}), too small to be "
                                       f"significant (< {crit.screen_chi2:g}) or material (raw < {min_raw:.0f}) "
                                       f"or far below the best candidate's"
                                       if eff_gain[n] > 0 else
                                       f"screened out: the linearised refit predicts no improvement (the "
                                       f"effective chi^2 would change by {-eff_gain[n]:+.1f}, raw {-g:+.1f})")}
            else:
                evals[n]["stats"]["predicted_delta_chi2"] = g
        last_eval = evals
        ranked = sorted((n for n in evals if evals[n]["accept"]), key=lambda n: -evals[n]["stats"]["delta_chi2"])
        rounds.append({
            "round": rnd + 1,
            "screening": screened,
            "candidates": {n: {**{k: v for k, v in e["stats"].items()}, "accepted": e["accept"],
                               "parameters": e["parameters"]} for n, e in evals.items()},
        })
        log(f"round {rnd + 1}: " + ", ".join(_round_entry(n, evals[n]) for n in evals) + " (* = accepted)")
        if not ranked:
            break
        top = ranked[0]
        te = evals[top]
        # equally good alternatives: significant, and within a few chi^2 of the best
        s2 = te["model"].ssr / max(te["model"].problem.n - te["model"].n_free, 1)
        scale = te["stats"]["n_effective"] / te["model"].problem.n / s2
        tol = max(crit.undecided_chi2, crit.undecided_fraction * te["stats"]["delta_chi2"] * scale)

        rivals = [n for n, e in evals.items()
                  if n != top and e["stats"]["significant"] and e["model"] is not None and e["accept"]
                  and (e["model"].ssr - te["model"].ssr) * scale < tol]
        if crit.polish_accepted and te["model"].result.message == "maximum number of iterations":
            # the accepted model is the next round's reference: left short of its optimum, any candidate's refit
            # gains chi^2 merely by iterating further (measured: thruster_deadtime named after a strong
            # buoyancy_depth whose refits all stopped at the iteration limit)
            te = {**te, "model": _polished(ev, te["model"], crit.polish_max_iter)}
            params_, ci, sig, _, warns, _ = _candidate_summary(te["model"], top)
            te.update(parameters=params_, ci=ci, significant=sig, warnings=warns)
            log(f"round {rnd + 1}: {top} refitted to convergence ({te['model'].result.n_iter} more it., "
                f"{te['model'].result.message}), chi2/N {te['model'].ssr / te['model'].problem.n:.3f}")
        entry = {
            "name": top, "parameters": te["parameters"], "ci": te["ci"], "evidence": {**te["stats"], "round": rnd + 1},
            "explanation": explain(top, te["parameters"], te["ci"], te["significant"]),
            "identified_parameters": te["significant"], "warnings": te["warnings"],
        }
        if rivals:
            entry["undecided_with"] = rivals
            for rv in rivals:
                sep = _separating_maneuver(te["model"].coefficients_effects(),
                                           evals[rv]["model"].coefficients_effects(), channels, vehicle)
                words = separating_words(top, rv)
                undecided.append({
                    "candidates": [top, rv],
                    "chi2": {top: te["model"].ssr, rv: evals[rv]["model"].ssr},
                    "parameters": {top: te["parameters"], rv: evals[rv]["parameters"]},
                    "reason": (f"{top} and {rv} fit these recordings equally well (effective chi^2 difference "
                               f"{(evals[rv]['model'].ssr - te['model'].ssr) * scale:.1f} < {tol:.1f}: both remove "
                               f"the misfit, and the recordings hold nothing that tells them apart)"),
                    "separating_maneuver": {**sep, **({"in_words": words} if words else {})},
                    "kept_in_model": top,
                })
        accepted.append(entry)
        current = te["model"]
    # backward elimination: with two or more effects, each earlier one must still earn its place next to the
    # later ones (an effect accepted first may have stood in for one found after it: measured, a uniform 1 %
    # thrust_gain named before the concealed cg_offset)
    dropped: list[dict[str, Any]] = []
    while len(accepted) >= 2 and crit.backward_elimination:
        cur_vals = _effect_values(current)
        init_vals = initial_states(current.space, current.result.x, ev)
        c_cur = current.coefficients_effects()[0]
        tries = []
        for ent in accepted[:-1]:
            nm = ent["name"]
            vals = {k: v for k, v in cur_vals.items() if not k.startswith(f"{nm}.")}
            sp = _space(coef_names, c_cur, base, vals, ev, fit_idx, init_vals, z_max, None)
            pr_r = Problem(ev, sp, fit_idx)
            pr_r.w = current.problem.w.copy()
            tries.append((nm, sp, pr_r))
        results = run_concurrently(ev, [levenberg_marquardt(pr, np.zeros(len(sp)), max_iter=max_iter,
                                                            min_sensitivity=0.3) for _, sp, pr in tries])
        worst = None
        for (nm, sp, pr_r), res in zip(tries, results, strict=True):
            if not res.success:
                continue
            red_m = _Model(sp, pr_r, res, [e for e in current.effects if e != nm])
            st = _stats(red_m, current, nm, crit)
            keep = st["significant"] and _material(st, crit)
            log(f"backward elimination: without {nm} chi2 +{st['delta_chi2_noise_units']:.0f} "
                f"(fraction {st['fraction_of_misfit_explained']:.2f}, p {st['p_value']:.2g}) -> "
                f"{'kept' if keep else 'dropped'}")
            if not keep and (worst is None or st["delta_chi2"] < worst[2]["delta_chi2"]):
                worst = (nm, red_m, st)
        if worst is None:
            break
        nm, current, st = worst
        ent = next(e for e in accepted if e["name"] == nm)
        accepted.remove(ent)
        dropped.append({"name": nm, "parameters": ent["parameters"], "ci": ent["ci"], "evidence": st,
                        "reason": (f"redundant once {', '.join(e['name'] for e in accepted)} joined the model: "
                                   f"removing it costs {st['delta_chi2_noise_units']:.0f} chi^2 "
                                   f"({st['fraction_of_misfit_explained']:.0%} of the misfit left, "
                                   f"p = {st['p_value']:.2g}; it had stood in for what was found after it)"),
                        "warnings": ent["warnings"]})
        undecided = [u for u in undecided if u["kept_in_model"] != nm]
    # rejected: everything evaluated in the last round and not accepted, plus untestable ones
    named = {e["name"] for e in accepted}
    rejected = list(dropped)
    for name, e in last_eval.items():
        if name in named or (e["accept"] and name not in named and False):
            continue
        rejected.append({"name": name, "parameters": e["parameters"], "ci": e["ci"],
                         "evidence": e["stats"], "reason": e["reason"] or "a better candidate was accepted",
                         "warnings": e["warnings"]})
    for name, why in untestable.items():
        if name not in named and name not in last_eval:
            rejected.append({"name": name, "parameters": {}, "ci": {}, "evidence": {},
                             "reason": f"not testable: {why}"})

    # 3. final model, held-out scores ------------------------------------------------------------------
    c1, e1 = current.coefficients_effects()
    # re-express accepted effect parameters from the final fit (later rounds refit earlier effects)
    fv = current.values()
    for ent in accepted:
        for k in list(ent["parameters"]):
            full = f"{ent['name']}.{k}"
            if full in fv:
                ent["parameters"][k] = fv[full]
        ent["explanation"] = explain(ent["name"], ent["parameters"], ent["ci"], ent["identified_parameters"])
    free_before, free_after, free_thesis, spread = holdout_predictions(
        ev, hold_idx, [(c0, e0), (c1, e1), (base, Effects())], windows, spread_of=0)
    nr_before = nrmse(ev, free_before, hold_idx, windows)
    nr_after = nrmse(ev, free_after, hold_idx, windows)
    nr_thesis = nrmse(ev, free_thesis, hold_idx, windows)

    def red(b: dict, a: dict) -> dict:
        return {rn: {c: (1 - a[rn][c] / b[rn][c]) if b[rn][c] and math.isfinite(b[rn][c]) else None for c in b[rn]}
                for rn in b}

    summary = _nrmse_summary(ev, hold_idx, windows, free_before, nr_before, nr_after, crit, spread)
    fit_section = {
        "holdout_nrmse_summary": summary,
        "holdout": [ev.recs[i].name for i in hold_idx],
        "holdout_mode": "recordings" if holdout else f"time split (last {1 - DEFAULT_SPLIT:.0%})",
        "thesis": {"coefficients": base.as_dict(), "holdout_nrmse": nr_thesis},
        "before": {"coefficients": c0.as_dict(), "effects": {}, "holdout_nrmse": nr_before,
                   "chi2_per_sample": baseline.ssr / prob0.n, "fitted_coefficients": coef_names},
        "after": {"coefficients": c1.as_dict(), "effects": e1.as_dict(), "holdout_nrmse": nr_after,
                  "chi2_per_sample": float(np.sum((current.result.r / current.problem.w) ** 2)) / current.problem.n
                  if current.result.r is not None else None},
        "nrmse_reduction": red(nr_before, nr_after),
        "nrmse_definition": "RMS(simulated - measured) / peak-to-peak of the measurement (at least 4 noise sigma), "
                            f"prediction of each held-out recording in windows of about {HOLDOUT_HORIZON:g} s, "
                            f"each simulated from its start state estimated from its own first {START_WINDOW:g} s",
        "selection": selection,
        "segment_s": segment,
        "dt": dt,
    }
    final_free = free_run_states(ev, fit_idx, c1, e1, initial_states(current.space, current.result.x, ev))
    unexplained = _unexplained(ev, current, final_free, crit)
    # --- issue #9 item 4: propose a missing term beyond the library (autolycus_mj/identification/_src/terms.py) ---
    proposed: list[dict[str, Any]] = []
    if unexplained and crit.propose_terms:
        from .terms import propose_terms

        proposed, term_notes = propose_terms(ev, current, dofs=[u["dof"] for u in unexplained], hold_idx=hold_idx,
                                             windows=windows, veto=veto, criteria=crit, log=log)
        notes += term_notes
    # --- end of the term proposal ---
    diag = Diagnosis(
        effects=accepted, rejected=rejected, undecided=undecided, unexplained=unexplained, mismatch=mismatch,
        proposed=proposed,
        fit=fit_section, coefficients=c1, fitted_effects=e1, baseline_coefficients=c0, rounds=rounds,
        wall_time_s=time.perf_counter() - t_start, notes=notes,
    )
    diag._plots = {"ev": ev, "fit_idx": fit_idx, "hold_idx": hold_idx, "before": free_before, "after": free_after,
                   "baseline_model": baseline, "final_model": current, "windows": windows,
                   "fit_before": free_run_states(ev, fit_idx, c0, e0, initial_states(space0, res0.x, ev)),
                   "fit_after": final_free}
    log(f"done: {diag.named}; unexplained {[u['dof'] for u in unexplained]}")
    if out_dir is not None:
        diag.write(out_dir, report=report)
    return diag


NRMSE_CRITERION = (
    "held-out NRMSE reduction = 1 - the geometric mean of NRMSE after / NRMSE before (each channel one vote: a "
    "channel no model predicts, with a large NRMSE in both, cannot mask the others), over the held-out "
    "(recording, channel) pairs where the baseline model's prediction misfit is significant (RMS error > "
    "{k:g} prediction sigma, the prediction sigma = sqrt(noise sigma^2 + the mean square spread of the baseline's "
    "prediction over the uncertainty of its own start estimate): a model that explains the data leaves about 1 "
    "sigma, and a channel that its start does not pin down is no evidence of missing physics); if there is none, "
    "over the pairs whose RMS error exceeds {k:g} noise sigma; NRMSE = RMS(simulated - measured) / "
    "peak-to-peak of the measurement (at least 4 sigma); if no held-out channel has such a misfit, over all of them"
)


def _rms_sigma(ev: Evaluator, states: dict[int, np.ndarray | None], recs: Sequence[int],
               windows: dict[int, tuple[float, float]],
               spread: dict[int, np.ndarray | None] | None = None) -> dict[str, dict[str, float]]:
    """Free-run RMS error in units of each channel's noise sigma, per recording and channel; with ``spread``
    (``fit.holdout_predictions(..., spread_of=)``) in units of the prediction's sigma, sqrt(noise^2 + mean spread^2)."""
    out: dict[str, dict[str, float]] = {}
    for r in recs:
        p, s = ev.recs[r], states.get(r)
        sp = spread.get(r) if spread is not None else None
        sel = np.ones(len(p.t), bool)
        if r in windows:
            sel = (p.t >= windows[r][0]) & (p.t <= windows[r][1])
        d: dict[str, float] = {}
        for c in p.channels:
            i = STATE_INDEX[c]
            m = sel & np.isfinite(p.y[:, i])
            if s is None or m.sum() < 2:
                d[c] = math.nan
                continue
            e = s[m, i] - p.y[m, i]
            if c in ("phi", "theta", "psi"):
                e = wrap(e)
            var = p.sigma[c] ** 2
            if spread is not None:
                if sp is None:  # a sigma point diverged: the start does not pin the prediction at all
                    d[c] = math.nan
                    continue
                var += float(np.nanmean(sp[m, i] ** 2))
            d[c] = float(np.sqrt(np.mean(e**2) / var))
        out[p.name] = d
    return out


def _nrmse_summary(ev: Evaluator, hold_idx: Sequence[int], windows: dict[int, tuple[float, float]],
                   free_before: dict[int, np.ndarray | None], nr_before: dict, nr_after: dict,
                   crit: Criteria, spread: dict[int, np.ndarray | None] | None = None) -> dict[str, Any]:
    """The held-out NRMSE criterion (:data:`NRMSE_CRITERION`): the channels the baseline gets wrong, and how
    much of their NRMSE the final model removes."""
    rs = _rms_sigma(ev, free_before, hold_idx, windows)
    ri = _rms_sigma(ev, free_before, hold_idx, windows, spread)

    def beyond(units: dict[str, dict[str, float]]) -> list[tuple[str, str]]:
        return [(rn, c) for rn in units for c in units[rn]
                if math.isfinite(units[rn][c]) and units[rn][c] > crit.misfit_sigma
                and math.isfinite(nr_before[rn][c]) and math.isfinite(nr_after[rn][c])]

    pairs = beyond(ri)
    basis = "misfit channels"
    if not pairs:  # the start's spread covers every misfit: the channels beyond the noise are the best evidence
        pairs = beyond(rs)
        basis = "noise-level misfit channels (none beyond the prediction sigma)"
    if not pairs:  # the baseline already predicts every held-out channel to within the threshold
        basis = "all channels (no held-out channel with a significant baseline misfit)"
        pairs = [(rn, c) for rn in rs for c in rs[rn]
                 if math.isfinite(nr_before[rn][c]) and math.isfinite(nr_after[rn][c])]
    b = float(np.mean([nr_before[rn][c] for rn, c in pairs])) if pairs else None
    a = float(np.mean([nr_after[rn][c] for rn, c in pairs])) if pairs else None
    ratios = [nr_after[rn][c] / nr_before[rn][c] for rn, c in pairs if nr_before[rn][c] > 0]
    gm = float(np.exp(np.mean(np.log(np.maximum(ratios, 1e-12))))) if ratios else None
    return {
        "definition": NRMSE_CRITERION.format(k=crit.misfit_sigma),
        "basis": basis,
        "channels": [f"{rn}/{c}" for rn, c in pairs],
        "baseline_rms_sigma": rs,
        "baseline_rms_prediction_sigma": ri,
        "mean_nrmse_before": b, "mean_nrmse_after": a,
        "reduction": (1 - gm) if gm is not None else None,
        "reduction_of_mean": (1 - a / b) if (a is not None and b) else None,
    }
