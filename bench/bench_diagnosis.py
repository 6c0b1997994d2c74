"""Diagnosis benchmark: confusion matrix (true concealed effect vs top named effect) and parameter recovery
over random campaigns, and the wall time of a 4-recording diagnosis.

    python bench/bench_diagnosis.py --n 20 --seed 0
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from autolycus_mj.effects import EFFECT_PARAMETERS
from autolycus_mj.identification import diagnose, synthesize_campaign

# (effect, parameter ranges) sampled uniformly; the checked parameter first
RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "buoyancy_depth": {"dB_dz": (0.1, 0.3), "z0": (1.0, 2.0)},
    "buoyancy_offset": {"dB": (0.08, 0.2)},
    "thruster_lag": {"tau": (0.5, 1.5)},
    "thruster_deadtime": {"delay": (0.3, 0.6)},
    "reverse_thrust_loss": {"eta": (0.6, 0.8)},
    "thrust_gain": {"gain_stbd": (0.7, 0.85)},
    "current": {"vx": (0.05, 0.1)},
    "linear_damping": {"Xu": (-8.0, -4.0)},
    "cg_offset": {"dz": (0.003, 0.005)},
    "none": {},
}
CHANNEL_SETS = (("u", "z", "theta", "psi"), ("u", "z", "theta", "psi", "x", "y"), ("u", "w", "z", "theta", "psi", "r"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=10, help="number of random campaigns")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    labels = list(RANGES)
    conf = {t: {p: 0 for p in [*EFFECT_PARAMETERS, "none"]} for t in labels}
    errors: dict[str, list[float]] = {k: [] for k in labels}
    walls = []
    for i in range(args.n):
        true = labels[i % len(labels)]
        params = {k: float(rng.uniform(*r)) for k, r in RANGES[true].items()}
        spec = {true: params} if true != "none" else None
        noise = float(rng.uniform(0.7, 1.5))
        chans = CHANNEL_SETS[int(rng.integers(len(CHANNEL_SETS)))]
        camp = synthesize_campaign(spec, seed=int(rng.integers(1 << 30)), noise=noise, channels=chans)
        t0 = time.perf_counter()
        d = diagnose(camp.recordings, holdout=camp.holdout, report=False)
        walls.append(time.perf_counter() - t0)
        top = d.named[0] if d.named else "none"
        conf[true][top] += 1
        if true != "none" and top == true:
            k, v = next(iter(params.items()))
            got = d.effects[0]["parameters"][k]
            if true == "thrust_gain":
                got = got / d.effects[0]["parameters"]["gain_port"]
            errors[true].append(abs(got - v) / abs(v))
        print(f"[{i + 1}/{args.n}] {true} {params} noise x{noise:.2f} {','.join(chans)} -> {d.named} "
              f"({walls[-1]:.0f} s)", flush=True)
    cols = [*EFFECT_PARAMETERS, "none"]
    short = {c: c[:10] for c in cols}
    print("\nconfusion matrix (rows: concealed, columns: named first)")
    print(f"{'':20s}" + "".join(f"{short[c]:>11s}" for c in cols))
    for t in labels:
        if sum(conf[t].values()):
            print(f"{t:20s}" + "".join(f"{conf[t][c]:11d}" for c in cols))
    print("\nparameter recovery (relative error of the checked parameter when named first)")
    for t, e in errors.items():
        if e:
            print(f"  {t:20s} median {100 * np.median(e):5.1f} %  max {100 * np.max(e):5.1f} %  (n = {len(e)})")
    print(f"\nwall time of a 4-recording diagnosis: median {np.median(walls):.1f} s, max {np.max(walls):.1f} s "
          f"(goal <= 120 s)")


if __name__ == "__main__":
    main()
