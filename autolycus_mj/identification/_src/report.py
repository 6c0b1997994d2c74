"""The diagnosis report: report.md with PNG plots, and overlay .rrd files (Rerun) where available."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...atomic import atomic_output
from ...recording import Recording, atomic_write_text
from .common import STATE_INDEX, UNIT, display_scale, wrap
from .fit import HOLDOUT_HORIZON
from .html_report import write_html_report

if TYPE_CHECKING:
    from .diagnose import Diagnosis


def _save(fig: Any, path: Path) -> None:
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")


def _sim_recording(ev: Any, i: int, s: np.ndarray, label: str) -> Recording:
    p = ev.recs[i]
    return Recording.from_states(p.t, s[:, :6], s[:, 6:], p.cmd, name=f"{p.name}_{label}")


def _plot_runs(ev: Any, idx: list[int], before: dict, after: dict, path: Path, title: str,
               highlight: dict[str, Any] | None = None, windows: dict | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chans = sorted({c for i in idx for c in ev.recs[i].channels}, key=lambda c: list(STATE_INDEX).index(c))
    head = 0.75  # inches above the panels for the title and the legend
    fig, axes = plt.subplots(len(idx), len(chans), figsize=(3.6 * len(chans), 2.3 * len(idx) + head),
                             squeeze=False)
    for a, i in enumerate(idx):
        p = ev.recs[i]
        for b, c in enumerate(chans):
            ax = axes[a][b]
            if c not in p.channels:
                ax.set_visible(False)
                continue
            k = STATE_INDEX[c]
            sc = display_scale(c)
            y = p.y[:, k].copy()
            if c == "psi" and np.isfinite(y).sum() > 1:  # heading without 360-degree jumps
                y[np.isfinite(y)] = np.unwrap(y[np.isfinite(y)])
            ax.plot(p.t, y * sc, ".", ms=1.5, color="0.5", label="measured")
            for st, col, lab in ((before, "tab:red", "before"), (after, "tab:blue", "after")):
                s = st.get(i)
                if s is not None:
                    v = s[:, k]
                    if c in ("phi", "theta", "psi"):
                        v = y + wrap(v - y) if c == "psi" else v
                    ax.plot(p.t, v * sc, "-", lw=1.0, color=col, label=lab)
            if highlight and highlight.get("recording") == p.name and highlight.get("channel") == c:
                ax.axvspan(highlight["t_start"], highlight["t_end"], color="orange", alpha=0.25,
                           label="located mismatch")
            if windows and i in windows:
                ax.axvspan(windows[i][0], windows[i][1], color="green", alpha=0.08, label="held-out window")
            ax.set_title(f"{p.name}: {c} ({UNIT[c]})", fontsize=8)
            ax.set_ylabel(f"{c} ({UNIT[c]})" + (", down" if c == "z" else ""), fontsize=7)
            if c == "z":
                ax.invert_yaxis()  # depth grows downwards, as in the maneuver plots
            ax.set_xlabel("t (s)", fontsize=7)
            ax.tick_params(labelsize=7)
    handles: dict[str, Any] = {}
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    top = 1 - head / fig.get_figheight()
    fig.suptitle(title, fontsize=10, y=1 - 0.12 / fig.get_figheight(), va="top")
    fig.tight_layout(rect=(0, 0, 1, top))
    if handles:  # one legend for every panel, the shaded bands included
        fig.legend(list(handles.values()), list(handles), loc="upper center", fontsize=7, ncol=len(handles),
                   bbox_to_anchor=(0.5, 1 - 0.38 / fig.get_figheight()), frameon=False)
    _save(fig, path)
    plt.close(fig)


def _plot_residuals(diag: Diagnosis, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pl = diag._plots
    ev = pl["ev"]
    models = (("before (baseline fit)", pl["baseline_model"], "tab:red"), ("after", pl["final_model"], "tab:blue"))
    chans = sorted({b.channel for b in models[0][1].problem.blocks}, key=lambda c: list(STATE_INDEX).index(c))
    fig, axes = plt.subplots(len(chans), 1, figsize=(11, 1.9 * len(chans)), squeeze=False)
    for k, c in enumerate(chans):
        ax = axes[k][0]
        for lab, m, col in models:
            r = m.result.r
            if r is None:
                continue
            r = r / m.problem.w
            off = 0.0
            for b in m.problem.blocks:
                if b.channel != c:
                    continue
                p = ev.recs[b.rec]
                ax.plot(off + p.t[b.samples], r[b.rows], lw=0.6, color=col, label=lab if off == 0 else None)
                off += p.duration + 5
        ax.axhspan(-2, 2, color="0.85", alpha=0.5, lw=0, label="±2 sigma (noise)")
        ax.set_ylabel(f"{c} / sigma", fontsize=8)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=7, loc="upper right")
    axes[-1][0].set_xlabel("t (s), recordings laid end to end (5 s apart)", fontsize=8)
    fig.suptitle("residuals (simulated - measured) in units of the estimated sensor noise", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.{nd}g}"
    return str(v)


def write_report(diag: Diagnosis, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    pl = diag._plots
    images: list[tuple[str, str]] = []
    if pl:
        ev = pl["ev"]
        try:
            _plot_runs(ev, pl["fit_idx"], pl["fit_before"], pl["fit_after"], out / "fit_recordings.png",
                       "fitted recordings: measured vs simulated (free run) before and after", diag.mismatch)
            images.append(("Fitted recordings", "fit_recordings.png"))
            _plot_runs(ev, pl["hold_idx"], pl["before"], pl["after"], out / "holdout.png",
                       f"held-out recordings: measured vs predicted (windows of {HOLDOUT_HORIZON:g} s) before "
                       "and after",
                       windows=pl.get("windows"))
            images.append(("Held-out recordings", "holdout.png"))
            _plot_residuals(diag, out / "residuals.png")
            images.append(("Residuals per channel (multiple-shooting fit)", "residuals.png"))
        except ImportError:
            pass
    rrd_note = _write_rrd(diag, out)
    L: list[str] = ["# Diagnosis", "", f"**{diag.headline}**", ""]
    from .diagnose import holdout_changes

    worse, _ = holdout_changes(diag.fit)
    if worse:
        L += ["**Held-out error worsens** after the fit on: " + ", ".join(
            f"`{rn}` {c} (NRMSE {q:.2f}x the baseline's)" for rn, c, q in worse) + ". The named effects do not "
              "generalise there (see the held-out table).", ""]
    m = diag.mismatch
    if m:
        L += ["## Where the model and the recordings disagree (baseline fit)", "",
              f"Largest mismatch: **{m['dof']}** ({m['channel']}) in recording `{m['recording']}`, "
              f"t = {m['t_start']:.1f}-{m['t_end']:.1f} s, {m['size_display']} ({m['size_sigma']:.1f} sigma).",
              ""]
        if m.get("regime"):
            L += [f"It is worst {m['regime']['worst']}.", ""]
        L += ["Misfit per channel (chi^2 per sample; 1 = noise): " +
              ", ".join(f"{c} {v:.2f}" for c, v in m["chi2_per_sample"].items()), ""]
    L += ["## Physics the model left out", ""]
    if diag.effects:
        for k, e in enumerate(diag.effects, 1):
            ev_ = e["evidence"]
            L.append(f"{k}. **{e['name']}**: {e['explanation']}.")
            L.append(f"   Evidence: chi^2 {ev_['chi2_before']:.0f} -> {ev_['chi2_after']:.0f} "
                     f"(N = {ev_['n_residuals']}, effective {ev_['n_effective']:.0f}), F-test p = "
                     f"{ev_['p_value']:.2g}, delta BIC = {ev_['delta_bic']:.0f}, "
                     + (f"{ev_['fraction_of_misfit_explained']:.0%} of the excess misfit removed."
                        if ev_["fraction_of_misfit_explained"] < 1 else
                        "all of the excess misfit removed (the fit reaches the noise level)."))
            ps = ", ".join(f"{p} = {_fmt(v, 4)}" + (f" ± {_fmt(e['ci'].get(p), 2)}" if e["ci"].get(p) else "")
                           for p, v in e["parameters"].items())
            L.append(f"   Parameters (95 % CI): {ps}.")
            if e.get("undecided_with"):
                L.append(f"   Undecided against: {', '.join(e['undecided_with'])} (see below).")
        L.append("")
    else:
        L += ["No candidate effect improves the fit significantly.", ""]
    if diag.undecided:
        L += ["## Undecided", ""]
        for u in diag.undecided:
            sm = u["separating_maneuver"]
            L.append(f"- {u['reason']}. Kept in the model: {u['kept_in_model']}. To separate them, record "
                     f"**{sm.get('in_words', sm['description'])}** (synth maneuver `{sm['maneuver']}`, predicted "
                     f"difference " + ", ".join(f"{c} {v:.1f} sigma" for c, v in
                                                 sm["predicted_rms_difference_sigma"].items()) + ").")
        L.append("")
    if diag.unexplained:
        L += ["## Unexplained", ""] + [f"- {u['description']}." for u in diag.unexplained] + [""]
    if getattr(diag, "proposed", None):  # terms beyond the effect library (_src/terms.py)
        L += ["## Proposed terms (outside the effect library; not in the fitted model)", "",
              "| term | DOF | coefficient | 95 % CI | unit |", "|---|---|---|---|---|"]
        L += [f"| {p['term']} | {p['dof']} | {_fmt(p['coefficient'], 4)} | ±{_fmt(p['ci'], 3)} | {p['unit']} |"
              for p in diag.proposed]
        L += [""] + [f"- {e}." for e in dict.fromkeys(p["explanation"] for p in diag.proposed)] + [""]
    f = diag.fit
    L += [f"## Held-out NRMSE (prediction, windows of {HOLDOUT_HORIZON:g} s)", "",
          f"Held out: {f['holdout_mode']}.", "",
          "| recording | channel | thesis | before | after | reduction |", "|---|---|---|---|---|---|"]
    for rn, d in f["before"]["holdout_nrmse"].items():
        for c, v in d.items():
            a = f["after"]["holdout_nrmse"][rn][c]
            t = f["thesis"]["holdout_nrmse"][rn][c]
            red = f["nrmse_reduction"][rn][c]
            rp = _fmt(red * 100 if red is not None else None)
            L.append(f"| {rn} | {c} | {_fmt(t)} | {_fmt(v)} | {_fmt(a)} | {rp} % |")
    L += ["", f"NRMSE: {f['nrmse_definition']}.", ""]
    sm_ = f.get("holdout_nrmse_summary")
    if sm_ and sm_.get("reduction") is not None:
        L += [f"**Held-out criterion**: NRMSE reduction {100 * sm_['reduction']:.0f} % (geometric mean of the "
              f"per-channel ratios) over {len(sm_['channels'])} channel(s) ({sm_['basis']}); their mean NRMSE "
              f"{sm_['mean_nrmse_before']:.4f} -> {sm_['mean_nrmse_after']:.4f}. "
              f"Definition: {sm_['definition']}.", ""]
    L += ["## Rejected candidates", "", "| effect | reason |", "|---|---|"]
    L += [f"| {r['name']} | {r['reason']} |" for r in diag.rejected]
    L += ["", "## Plots", ""] + [f"### {t}\n\n![{t}]({p})\n" for t, p in images]
    if rrd_note:
        L += ["", rrd_note]
    if diag.notes:
        L += ["", "## Notes", ""] + [f"- {n}" for n in diag.notes]
    L += ["", f"Wall time: {diag.wall_time_s:.1f} s."]
    atomic_write_text(out / "report.md", "\n".join(L) + "\n")
    write_html_report(diag, out, images)  # the same report as one self-contained HTML file (report.html)


def _write_rrd(diag: Diagnosis, out: Path) -> str:
    pl = diag._plots
    if not pl:
        return ""
    try:
        from ...visualization import log_overlay  # type: ignore[attr-defined]
    except (ImportError, AttributeError) as exc:
        diag.notes.append(f"overlay.rrd not written: the Rerun overlay is unavailable ({exc})")
        return ""
    ev = pl["ev"]
    idx = pl["fit_idx"]
    name = diag.mismatch.get("recording") if diag.mismatch else None
    written = []
    try:
        for i in idx:
            p = ev.recs[i]
            sims = []
            for st, lab in ((pl["fit_before"], "before"), (pl["fit_after"], "after")):
                if st.get(i) is not None:
                    sims.append((lab, _sim_recording(ev, i, st[i], lab)))
            meas = p.rec
            target = out / ("overlay.rrd" if (p.name == name or (name is None and i == idx[0])) else
                            f"overlay_{p.name}.rrd")
            log_overlay(meas, sims, target)
            written.append(target.name)
    except Exception as exc:  # noqa: BLE001 - the report must not fail because of the viewer
        diag.notes.append(f"overlay.rrd not written: {type(exc).__name__}: {exc}")
        return ""
    return "Rerun overlays (measured vs before/after): " + ", ".join(f"`{w}`" for w in written) + \
        " (`overlay.rrd` is the recording with the largest mismatch)."
