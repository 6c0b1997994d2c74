"""The chapter-5 maneuvers against the thesis's simulation figures, their analysis, and the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from autolycus_mj import cli
from autolycus_mj.maneuvers import MANEUVERS, simulate_maneuver, steady_state, validate
from autolycus_mj.recording import COLUMNS, Recording, read_recording

STEADY_ROWS = [
    ("surge", "surge speed"),
    ("descent_20g", "descent rate dz/dt"),
    ("descent_53g", "descent rate dz/dt"),
    ("descent_full_thrust", "descent rate dz/dt"),
    ("wide_turn", "yaw rate |r|"),
    ("wide_turn", "turning diameter (last circle)"),
    ("wide_turn", "surge speed"),
    ("narrow_turn", "yaw rate |r|"),
    ("narrow_turn", "turning diameter (second circle)"),
]


@pytest.fixture(scope="module")
def rows():
    return {(r.maneuver, r.quantity): r for r in validate("final")}


def test_registry_matches_the_thesis():
    assert list(MANEUVERS) == ["surge", "descent_20g", "descent_53g", "descent_full_thrust", "wide_turn",
                               "narrow_turn"]
    assert MANEUVERS["surge"].thrust == (1.75, 1.75, 0.0, 0.0)
    assert MANEUVERS["descent_20g"].ballast == 0.205 and MANEUVERS["descent_53g"].ballast == 0.524
    assert MANEUVERS["descent_full_thrust"].thrust == (0.0, 0.0, 0.75, 0.60)
    assert MANEUVERS["wide_turn"].thrust == (0.0, 1.75, 0.0, 0.0)
    assert MANEUVERS["narrow_turn"].thrust == (-1.5, 1.6, 0.0, 0.0)
    with pytest.raises(KeyError, match="unknown maneuver"):
        simulate_maneuver("loop")


@pytest.mark.parametrize(("maneuver", "quantity"), STEADY_ROWS)
def test_steady_state_within_3_percent_of_the_thesis(rows, maneuver, quantity):
    r = rows[(maneuver, quantity)]
    assert r.tolerance_pct == 3.0
    assert r.status == "pass", f"{maneuver} {quantity}: model {r.model:.4g} vs thesis {r.thesis} ({r.diff_pct:+.1f} %)"
    assert abs(r.model - r.thesis) <= 0.03 * abs(r.thesis)


def test_every_row_is_accounted_for(rows):
    graded = {k for k, r in rows.items() if r.status != "info"}
    assert graded == set(STEADY_ROWS) | {("surge", "pitch oscillation period"),
                                         ("surge", "pitch oscillation amplitude (half p-p)")}


def test_surge_pitch_oscillation_period(rows):
    r = rows[("surge", "pitch oscillation period")]
    assert r.tolerance_pct == 20.0
    assert abs(r.model - 27.0) <= 0.2 * 27.0, r.model
    assert r.status == "pass"


@pytest.mark.xfail(
    strict=True,
    reason="measured +-1.52 deg half peak-to-peak (extremes -1.77/+1.28 deg) vs the thesis's '+-2 deg': the thesis's "
    "autodynsc.m solves the coupled accelerations in one sequential pass (qdot = 0 in the surge and heave "
    "equations), which gives +-1.78 deg; iterated to the exact coupled solution its own equations give +-1.49 deg, "
    "which this model reproduces",
)
def test_surge_pitch_oscillation_amplitude(rows):
    r = rows[("surge", "pitch oscillation amplitude (half p-p)")]
    assert abs(r.model - 2.0) <= 0.2 * 2.0, r.model


def test_surge_amplitude_is_what_exact_coupling_gives(rows):
    # the honest assertion about the amplitude: about 1.5 deg (the coupled solution of the thesis's equations)
    r = rows[("surge", "pitch oscillation amplitude (half p-p)")]
    assert 1.3 < r.model < 1.7
    assert r.status == "FAIL"  # and the table says so


# The thesis's equations as printed in Appendix A-2 (autodynsc.m), final coefficients (autosc.m) and the thesis's
# mass properties, for the surge (no lateral motion: v = p = r = phi = psi = 0 stay exactly 0, so only the
# vertical-plane equations are needed). autodynsc.m sets udot = wdot = qdot = 0 and then evaluates the surge,
# heave and pitch equations in turn, each with the accelerations computed so far: one sequential pass. Repeating
# the pass converges to the exact coupled solution.
def _autodynsc_surge(y, passes):
    m, iyy, xg, zg, zp = 18.04, 3.97806, 0.0053, 0.0083, -0.002
    w_ = b_ = m * 9.81
    xud, xuu, zwd, zww, zqd, mqd, mqq, mww = -0.4 * m, -40.0, -30.0, -250.0, -0.5, -4.0, -70.0, -20.0
    tport = tstbd = 1.75
    u, w, q, x, z, theta = y
    udot = wdot = qdot = 0.0
    for _ in range(passes):
        udot = (zwd * w * q + zqd * q**2 + xuu * u * abs(u) + tport + tstbd - (w_ - b_) * math.sin(theta)
                - m * w * q + m * xg * q**2 - m * zg * qdot) / (m - xud)
        wdot = (zqd * qdot - xud * u * q + zww * w * abs(w) + (w_ - b_) * math.cos(theta) + m * u * q
                + m * zg * q**2 + m * xg * qdot) / (m - zwd)
        qdot = (zqd * (wdot - u * q) - (zwd - xud) * w * u + mqq * q * abs(q) + mww * w * abs(w)
                + (tport + tstbd) * zp - zg * w_ * math.sin(theta) - xg * (w_ - b_) * math.cos(theta)
                - m * (zg * (udot + w * q) - xg * (wdot - u * q))) / (iyy - mqd)
    ct, st = math.cos(theta), math.sin(theta)
    return [udot, wdot, qdot, ct * u + st * w, -st * u + ct * w, q]


def _thesis_surge_pitch(passes):
    t = np.arange(0.0, 120.0 + 1e-9, 0.1)
    sol = solve_ivp(lambda _, y: _autodynsc_surge(y, passes), (0, 120), np.zeros(6), t_eval=t, rtol=1e-9,
                    atol=1e-12)
    rec = _synthetic(t, u=sol.y[0], w=sol.y[1], q=sol.y[2], x=sol.y[3], z=sol.y[4], theta=sol.y[5])
    s = steady_state(rec, "surge")
    return s["pitch_period"], math.degrees(s["pitch_amplitude"])


def test_the_thesis_sequential_scheme_explains_the_amplitude_gap(rows):
    period_seq, amp_seq = _thesis_surge_pitch(passes=1)  # what the thesis's MATLAB integrated
    period_exact, amp_exact = _thesis_surge_pitch(passes=6)  # the same equations, coupled solution
    assert abs(amp_seq - 2.0) <= 0.2 * 2.0  # reproduces the thesis's "+-2 deg" (1.78)
    assert 26.0 < period_seq < 28.0
    assert amp_exact < 0.9 * amp_seq  # the one-pass approximation inflates the amplitude by ~20 %
    model_amp = rows[("surge", "pitch oscillation amplitude (half p-p)")].model
    model_period = rows[("surge", "pitch oscillation period")].model
    assert model_amp == pytest.approx(amp_exact, rel=0.05)  # (mass properties differ slightly: item 8, xG, zG)
    assert model_period == pytest.approx(period_exact, rel=0.02)


def _synthetic(t, **channels) -> Recording:
    n = len(t)
    ch = {k: np.zeros(n) for k in ("u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi")}
    ch.update(channels)
    return Recording(t, np.zeros((n, 4)), ch, name="synthetic")


def test_steady_state_analysis_on_known_signals():
    t = np.arange(0.0, 200.0, 0.1)
    period, amp = 20.0, math.radians(1.5)
    rec = _synthetic(t, u=np.full_like(t, 0.3), theta=amp * np.sin(2 * math.pi * t / period), z=0.05 * t)
    s = steady_state(rec)
    assert s["pitch_period"] == pytest.approx(period, rel=1e-3)
    assert s["pitch_amplitude"] == pytest.approx(amp, rel=1e-3)
    assert s["descent_rate"] == pytest.approx(0.05, rel=1e-9)
    assert s["surge_speed"] == pytest.approx(0.3)
    assert math.isnan(s["turning_diameter"])

    # a circle of radius 2 m flown at 0.2 m/s to port (r < 0)
    r = -0.1
    psi = r * t
    rec = _synthetic(t, u=np.full_like(t, 0.2), r=np.full_like(t, r), psi=np.angle(np.exp(1j * psi)),
                     x=2.0 * np.sin(-psi), y=-2.0 * (1 - np.cos(psi)))
    s = steady_state(rec)
    assert s["turning_diameter"] == pytest.approx(4.0, rel=1e-6)
    assert s["turning_diameter_first"] == pytest.approx(4.0, rel=1e-6)
    assert s["turning_diameter_sog"] == pytest.approx(4.0, rel=1e-3)
    assert s["yaw_rate"] == pytest.approx(r)


# ------------------------------------------------------------------------------------------ CLI
def test_cli_simulate_surge(tmp_path, capsys):
    rc = cli.main(["simulate", "surge", "--duration", "20", "--out", str(tmp_path)])
    assert rc == 0
    csv = tmp_path / "surge.csv"
    header = csv.read_text().splitlines()[0].split(",")
    assert header == list(COLUMNS)
    assert header == ["t", "u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi",
                      "T_port", "T_stbd", "T_fore", "T_aft"]
    rec = read_recording(csv)
    assert rec.t[-1] == pytest.approx(20.0)
    assert rec.meta["maneuver"] == "surge" and rec.meta["coefficients"] == "final"
    assert rec.meta["ballast_N"] == 0.0 and rec.meta["dt"] == 0.01
    assert np.all(rec["T_port"] == 1.75)
    for suffix in ("body", "earth", "track", "thrust"):
        png = tmp_path / f"surge_{suffix}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out
    assert "surge_speed" in out and "deg" in out


def test_cli_simulate_schedule(tmp_path):
    rc = cli.main(["simulate", "--schedule", "0: 1.75 1.75 0 0; 10: 0 0 0.5 0.5", "--duration", "20",
                   "--ballast", "0.1", "--out", str(tmp_path), "--no-plots"])
    assert rc == 0
    rec = read_recording(tmp_path / "custom.csv")
    assert rec.meta["ballast_N"] == 0.1
    before, after = rec.t < 10 - 1e-9, rec.t >= 10
    assert np.all(rec["T_stbd"][before] == 1.75) and np.all(rec["T_stbd"][after] == 0.0)
    assert np.all(rec["T_fore"][after] == 0.5)
    assert rec["z"][-1] > rec["z"][np.searchsorted(rec.t, 10.0)]  # pushed down after 10 s
    assert not list(tmp_path.glob("*.png"))

    # the same schedule from a file
    rc = cli.main(["simulate", "--schedule-file", str(tmp_path / "custom.csv"), "--out", str(tmp_path / "again"),
                   "--no-plots", "--ballast", "0.1"])
    assert rc == 0
    again = read_recording(tmp_path / "again" / "custom.csv")
    np.testing.assert_allclose(again["z"], rec["z"], atol=1e-9)


@pytest.mark.parametrize("bad", ["0: 1.75 1.75 0", "5: 1 1 0 0", "0: a b c d", "0: 1 1 0 0; 0: 0 0 0 0", ""])
def test_cli_bad_schedule(tmp_path, capsys, bad):
    rc = cli.main(["simulate", "--schedule", bad, "--out", str(tmp_path)])
    assert rc != 0
    err = capsys.readouterr().err
    assert "schedule" in err
    assert not list(tmp_path.glob("*.csv"))


def test_cli_needs_a_maneuver_or_a_schedule(tmp_path, capsys):
    assert cli.main(["simulate", "--out", str(tmp_path)]) != 0
    assert "MANEUVER" in capsys.readouterr().err
    assert cli.main(["simulate", "surge", "--schedule", "0: 1 1 0 0", "--out", str(tmp_path)]) != 0


def test_cli_validate_json(tmp_path, capsys):
    path = tmp_path / "v.json"
    rc = cli.main(["validate", "--maneuver", "descent_20g", "--maneuver", "surge", "--json", str(path)])
    assert rc == 0  # the amplitude row fails, but without --strict that is reported, not an error
    doc = json.loads(path.read_text())
    assert doc["coefficients"] == "final" and doc["passed"] is False
    by = {(r["maneuver"], r["quantity"]): r for r in doc["rows"]}
    assert by[("descent_20g", "descent rate dz/dt")]["status"] == "pass"
    assert by[("surge", "pitch oscillation amplitude (half p-p)")]["status"] == "FAIL"
    out = capsys.readouterr().out
    assert "FAIL" in out and "descent_20g" in out
    assert cli.main(["validate", "--maneuver", "surge", "--strict"]) == 1
    assert cli.main(["validate", "--maneuver", "descent_53g", "--strict"]) == 0


def test_cli_rerun_hook(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "autolycus_mj.visualization", None)  # as if the module were missing
    rc = cli.main(["simulate", "descent_20g", "--duration", "5", "--out", str(tmp_path), "--no-plots",
                   "--rerun", str(tmp_path / "d.rrd")])
    assert rc == 1
    assert "--rerun needs autolycus_mj.visualization" in capsys.readouterr().err
    assert (tmp_path / "descent_20g.csv").exists()  # the recording itself was still written


def test_strip_set_misses_the_thesis_as_chapter_5_says():
    # the strip-theory estimates were the starting point the thesis had to correct: descent at sqrt(0.205 / 81.13)
    # = 0.050 m/s instead of 0.028, and a surge that tumbles in pitch (Fig. 5-3)
    rows = {(r.maneuver, r.quantity): r for r in validate("strip", maneuvers=["descent_20g", "surge"])}
    d = rows[("descent_20g", "descent rate dz/dt")]
    assert d.status == "FAIL" and d.model == pytest.approx(math.sqrt(0.205 / 81.1292), rel=0.01)
    assert rows[("surge", "pitch oscillation amplitude (half p-p)")].model > 30.0


# ------------------------------------------------------------------ graded against the real vehicle (issue #11)
def test_narrow_turn_is_graded_against_the_real_steady_yaw_rate(rows):
    from autolycus_mj.maneuvers import NARROW_TURN_YAW_RATE

    # Table 5-2: 360 deg at 49.1 s, 720 deg at 93.6 s (second circle), not the cumulative means 6.4-7.7 deg/s
    assert NARROW_TURN_YAW_RATE == pytest.approx(8.09, abs=0.005)
    r = rows[("narrow_turn", "yaw rate |r|")]
    assert r.status == "pass"  # the model reproduces the thesis's simulation (6.1 deg/s) ...
    assert r.real_status == "FAIL" and r.passed_real is False  # ... which turned 25 % slower than the vehicle
    assert r.real_gap_pct == pytest.approx(100.0 * (r.model - NARROW_TURN_YAW_RATE) / NARROW_TURN_YAW_RATE)
    assert r.real_gap_pct < -20.0


def test_53g_descent_is_graded_as_two_rates(rows):
    steady = rows[("descent_53g", "descent rate dz/dt")]
    assert steady.real_gap_pct is None and steady.real_status == "info"  # no range for a constant rate to fall in
    first = rows[("descent_53g", "descent rate, first 15 s")]
    late = rows[("descent_53g", "descent rate, 15-65 s")]
    assert first.real_tolerance_pct == 10.0 and late.real_tolerance_pct == 10.0
    # a constant-buoyancy model descends at one rate: the later phase is no faster than the first
    assert late.model < 1.3 * first.model
    assert late.real_status == "FAIL" and late.real_gap_pct < -25.0  # the vehicle sank at about 0.07 m/s
    assert first.real_status in ("pass", "FAIL")


def test_real_grades_and_strict_real_cli(tmp_path, capsys):
    from autolycus_mj.maneuvers import format_validation

    rows_ = validate("final", maneuvers=["narrow_turn"])
    text = format_validation(rows_)
    assert "real status" in text and "against the real vehicle: " in text
    path = tmp_path / "v.json"
    assert cli.main(["validate", "--maneuver", "narrow_turn", "--strict", "--json", str(path)]) == 0
    doc = json.loads(path.read_text())
    assert doc["passed"] is True and doc["passed_real"] is False
    assert cli.main(["validate", "--maneuver", "narrow_turn", "--strict-real"]) == 1
    assert cli.main(["validate", "--maneuver", "descent_full_thrust", "--strict-real"]) == 0
    capsys.readouterr()
