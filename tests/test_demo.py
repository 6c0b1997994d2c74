"""The README's main job stays true: the demo runs end to end and writes what it promises."""

from __future__ import annotations

import json

import pytest

from autolycus_mj.cli import main
from autolycus_mj.recording import read_recording


@pytest.mark.slow
def test_demo_quick_runs_end_to_end(tmp_path, capsys) -> None:
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "passed" in out and "demo done" in out
    # 1. maneuvers: six recordings with plots
    for name in ("surge", "descent_20g", "descent_53g", "descent_full_thrust", "wide_turn", "narrow_turn"):
        rec = read_recording(tmp_path / "maneuvers" / f"{name}.csv")
        assert len(rec) > 100
        assert (tmp_path / "maneuvers" / f"{name}_track.png").stat().st_size > 1000
    # 2. learned controller: Rerun recordings and metrics for ppo, pid, thesis
    assert (tmp_path / "controller" / "ppo.rrd").stat().st_size > 1000
    metrics = json.loads((tmp_path / "controller" / "metrics.json").read_text())
    assert set(metrics) == {"ppo", "pid", "thesis"}
    # 3. diagnosis: reports and the machine-readable summary
    summary = json.loads((tmp_path / "diagnosis" / "summary.json").read_text())
    assert summary["synthetic"]["named"][0]["name"] == "buoyancy_depth"
    assert list((tmp_path / "diagnosis").rglob("diagnosis.json"))
