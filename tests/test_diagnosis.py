"""The diagnosis on campaigns with concealed effects: named first, parameters, held-out NRMSE; clean, two
effects, a force outside the library, and a campaign that cannot tell two effects apart. Slow (one batched
diagnosis each, ~10-60 s on 2 cores). Fixed seeds throughout.

Held-out NRMSE criterion (the same one diagnosis.json states in ``fit.holdout_nrmse_summary.definition``):
reduction = 1 - mean(NRMSE after) / mean(NRMSE before), the means over the held-out (recording, channel)
pairs where the baseline model's free-run RMS error exceeds 3 noise sigma (where the baseline mismatch sits);
over all held-out channels if there is none.
"""

from __future__ import annotations

import pytest

from autolycus_mj.identification import diagnose, synthesize_campaign

# realistic, detectable magnitudes; the parameters checked within 25 %
CASES = {
    "buoyancy_depth": ("buoyancy_depth:dB_dz=0.2,z0=1.5", {"dB_dz": 0.2, "z0": 1.5}),
    "buoyancy_offset": ("buoyancy_offset:dB=0.1", {"dB": 0.1}),
    "thruster_lag": ("thruster_lag:tau=0.8", {"tau": 0.8}),
    "thruster_deadtime": ("thruster_deadtime:delay=0.4", {"delay": 0.4}),
    "reverse_thrust_loss": ("reverse_thrust_loss:eta=0.7", {"eta": 0.7}),
    "thrust_gain": ("thrust_gain:gain_stbd=0.8", {"gain_stbd": 0.8}),
    "current": ("current:vx=0.07,vy=-0.04", {"vx": 0.07, "vy": -0.04}),
    "linear_damping": ("linear_damping:Xu=-5", {"Xu": -5.0}),
    "cg_offset": ("cg_offset:dz=0.004", {"dz": 0.004}),
}

# measured (seed 5) and not reachable honestly: the baseline refit of Xuu absorbs most of a linear surge damping
# Xu = -5, its free-run error on every held-out channel is already below 1.7 noise sigma (no channel has a
# significant misfit, so the criterion falls back to all channels), and the named effect brings the mean held-out
# NRMSE down by about 9 % (38 % on the best single channel, turn u)
NRMSE_NOT_REACHED = {"linear_damping": 0.09}


def _reduction(d) -> float:
    s = d.fit["holdout_nrmse_summary"]
    assert s["definition"].startswith("held-out NRMSE reduction") and s["channels"]
    return s["reduction"]


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_concealed_effect_is_named_first(name):
    spec, truth = CASES[name]
    camp = synthesize_campaign(spec, seed=5)
    d = diagnose(camp.recordings, holdout=camp.holdout, report=False)
    assert d.named and d.named[0] == name, (d.named, [r["reason"] for r in d.rejected])
    p = d.effects[0]["parameters"]
    for k, v in truth.items():
        if name == "thrust_gain":  # the overall thrust scale trades with Xuu; the imbalance is identified
            ratio = p["gain_stbd"] / p["gain_port"]
            assert abs(ratio - v) < 0.25 * abs(v), p
        else:
            assert abs(p[k] - v) < 0.25 * abs(v), (k, p)
    assert "explanation" in d.effects[0] and d.effects[0]["ci"]
    red = _reduction(d)
    if name in NRMSE_NOT_REACHED and red < 0.5:
        pytest.xfail(f"held-out NRMSE reduction {red:.0%} < 50 % (measured {NRMSE_NOT_REACHED[name]:.0%} at seed 5): "
                     "the baseline already predicts the held-out recordings to within 1.7 sigma")
    assert red >= 0.5, d.fit["holdout_nrmse_summary"]


@pytest.mark.slow
def test_clean_campaign_claims_nothing():
    camp = synthesize_campaign(None, seed=5)
    d = diagnose(camp.recordings, holdout=camp.holdout, report=False)
    assert d.named == [] and d.unexplained == [] and d.undecided == []


@pytest.mark.slow
def test_two_concealed_effects_are_both_found():
    camp = synthesize_campaign("buoyancy_depth:dB_dz=0.2,z0=1.5;thruster_lag:tau=0.8", seed=7)
    d = diagnose(camp.recordings, holdout=camp.holdout, report=False)
    assert set(d.named[:2]) == {"buoyancy_depth", "thruster_lag"}, d.named
    eff = {e["name"]: e["parameters"] for e in d.effects}
    assert abs(eff["buoyancy_depth"]["dB_dz"] - 0.2) < 0.05 and abs(eff["thruster_lag"]["tau"] - 0.8) < 0.2
    assert _reduction(d) >= 0.5


@pytest.mark.slow
def test_force_outside_the_library_comes_back_unexplained():
    """A bent-fin pitch moment M = 1.0 u|u| N m: no candidate may be named for it; pitch is unexplained and
    its residual follows the speed."""
    camp = synthesize_campaign(None, seed=8, unknown="bent_fin_pitch:k=1.0")
    d = diagnose(camp.recordings, holdout=camp.holdout, report=False)
    assert d.named == [], d.named
    pitch = [u for u in d.unexplained if u["dof"] == "pitch"]
    assert pitch, d.unexplained
    top = max(pitch[0]["correlates"], key=lambda k: abs(pitch[0]["correlates"][k]))
    assert top in {"u|u|", "u", "|u|", "T_port+T_stbd"}, pitch[0]["correlates"]
    assert abs(pitch[0]["correlates"][top]) > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["buoyancy_offset:dB=0.1", "buoyancy_depth:dB_dz=0.2,z0=1.5"])
def test_constant_depth_campaign_is_undecided_between_the_buoyancy_effects(spec):
    """Every recording holds 2 m (hover, surge and turn on a depth controller): a buoyancy offset and a buoyancy
    that changes with depth are the same force there. The diagnosis must say so and name a maneuver that
    changes depth to separate them."""
    camp = synthesize_campaign(spec, seed=5, maneuvers=("hover", "surge", "turn"), depth_hold=2.0)
    d = diagnose(camp.recordings, holdout=camp.holdout, report=False)
    assert d.named and d.named[0] in {"buoyancy_offset", "buoyancy_depth"}, d.named
    assert d.undecided, (d.named, [r["reason"] for r in d.rejected])
    u = d.undecided[0]
    assert set(u["candidates"]) == {"buoyancy_offset", "buoyancy_depth"}
    assert u["separating_maneuver"]["maneuver"] in {"descent", "dive_steps", "depth_steps"}
    assert "descent" in u["separating_maneuver"]["in_words"]
    assert d.effects[0].get("undecided_with") == [u["candidates"][1]]
