"""The fixed concealed-effect matrix of ``tests/test_diagnosis.py`` as one run, with a table.

    python bench/bench_diagnosis_matrix.py --out /tmp/matrix.jsonl                  # all 12 cases (~30-60 min)
    python bench/bench_diagnosis_matrix.py --out /tmp/m.jsonl thruster_lag clean:0.0   # some of them
    python bench/bench_diagnosis_matrix.py --report /tmp/matrix.jsonl                # the table again

Cases: every effect of the test's ``CASES`` (truth seed 5, its channel subset), ``clean:E`` (no effect, truth
coefficients and inertias off by E, seed 1, "real" channels) and ``pair`` (buoyancy_depth + thruster_lag, seed
7). Recordings come from the independent truth model (``autolycus_mj.truth``), 4 fitted + 4 held out. A case
passes as in the tests: the right effect named first, its checked parameters within 25 %, held-out NRMSE down
>= 50 %; a clean campaign names nothing; the pair names both. One JSON line per case is appended to ``--out`` as
it finishes (the cases are read from the test module, so they are defined once).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PAIR = "buoyancy_depth:dB_dz=0.2,z0=1.5;thruster_lag:tau=0.8"


def _cases() -> dict[str, tuple[str, dict[str, float], str]]:
    spec = importlib.util.spec_from_file_location("_test_diagnosis_cases", ROOT / "tests" / "test_diagnosis.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return dict(mod.CASES)


def run_case(name: str, cases: dict[str, Any]) -> dict[str, Any]:
    from autolycus_mj.identification import diagnose
    from autolycus_mj.truth import campaign

    if name.startswith("clean:"):
        spec, truth, chans, seed, ce = None, {}, "real", 1, float(name.split(":", 1)[1])
    elif name == "pair":
        spec, truth, chans, seed, ce = PAIR, {"dB_dz": 0.2, "tau": 0.8}, "real", 7, 0.0
    elif name in cases:
        (spec, truth, chans), seed, ce = cases[name], 5, 0.0
    else:
        raise SystemExit(f"unknown case {name!r}; known: {[*cases, 'clean:0.0', 'clean:0.1', 'pair']}")
    with tempfile.TemporaryDirectory() as tmp:
        camp = campaign(Path(tmp) / "camp", effects=spec, channels=chans, seed=seed, coefficient_error=ce)
        t0 = time.perf_counter()
        d = diagnose(camp.recordings, holdout=camp.holdout, report=False)
        wall = time.perf_counter() - t0
    return {
        "case": name, "channels": chans, "named": d.named, "params": [e["parameters"] for e in d.effects],
        "truth": truth, "reduction": d.fit["holdout_nrmse_summary"]["reduction"], "wall_s": round(wall, 1),
        "headline": d.headline,
        "dropped": [r["name"] for r in d.rejected if r["reason"].startswith("redundant")],
        "proposed": [(p["term"], p["coefficient"]) for p in d.proposed],
    }


def _param_error(r: dict[str, Any]) -> float | None:
    n, t = r["case"], r["truth"]
    if n in ("pair",) or n.startswith("clean") or not r["named"] or r["named"][0] != n:
        return None
    p = r["params"][0]
    if n == "thrust_gain":
        return abs(p["gain_stbd"] / p["gain_port"] - t["gain_stbd"]) / t["gain_stbd"]
    if n == "current":
        return math.hypot(p["vx"] - t["vx"], p["vy"] - t["vy"]) / math.hypot(t["vx"], t["vy"])
    return max(abs(p[k] - v) / abs(v) for k, v in t.items())


def passes(r: dict[str, Any]) -> bool:
    if r["case"].startswith("clean"):
        return r["named"] == []
    red = r["reduction"] is not None and r["reduction"] >= 0.5
    if r["case"] == "pair":
        got = dict(zip(r["named"], r["params"], strict=False))
        return (set(r["named"][:2]) == {"buoyancy_depth", "thruster_lag"} and red
                and abs(got["buoyancy_depth"]["dB_dz"] - 0.2) < 0.05 and abs(got["thruster_lag"]["tau"] - 0.8) < 0.2)
    e = _param_error(r)
    return e is not None and e < 0.25 and red


def table(rows: list[dict[str, Any]]) -> str:
    out = ["| case | channels | named | parameter error | held-out NRMSE | wall | result |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        e = _param_error(r)
        red = r["reduction"]
        out.append(f"| {r['case']} | {r['channels']} | {', '.join(r['named']) or 'nothing'} | "
                   f"{'' if e is None else f'{100 * e:.0f} %'} | {'' if red is None else f'{-100 * red:+.0f} %'} | "
                   f"{r['wall_s']:.0f} s | {'pass' if passes(r) else 'FAIL'} |")
    ok = sum(passes(r) for r in rows)
    walls = sorted(r["wall_s"] for r in rows)
    out.append(f"\n{ok} of {len(rows)} pass; wall time median {walls[len(walls) // 2]:.0f} s, max {walls[-1]:.0f} s"
               if rows else "no cases")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("cases", nargs="*", help="case names (default: all)")
    ap.add_argument("--out", type=Path, help="append one JSON line per case to this file")
    ap.add_argument("--report", type=Path, help="print the table of an earlier --out file and stop")
    a = ap.parse_args(argv)
    if a.report:
        print(table([json.loads(x) for x in a.report.read_text().splitlines() if x.strip()]))
        return 0
    cases = _cases()
    names = a.cases or ["clean:0.0", "clean:0.1", *cases, "pair"]
    rows = []
    for n in names:
        r = run_case(n, cases)
        rows.append(r)
        print(json.dumps(r), flush=True)
        if a.out:
            with a.out.open("a") as f:
                f.write(json.dumps(r) + "\n")
    print(table(rows))
    return 0 if all(passes(r) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
