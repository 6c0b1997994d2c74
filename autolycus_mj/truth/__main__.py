"""``python -m autolycus_mj.truth OUT [options]``: write one truth campaign (see README.md in this folder)."""

from __future__ import annotations

import argparse
import json
import sys

from .campaign import campaign
from .maneuvers import DEFAULT_MANEUVERS, MANEUVERS


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m autolycus_mj.truth", description=__doc__)
    ap.add_argument("out", help="output folder (recordings, holdout/, truth/)")
    ap.add_argument("--effects", default="", help="library effects, e.g. 'thruster_lag:tau=0.5;current:vx=0.05'")
    ap.add_argument("--unknown", default="", help="effects outside the library, e.g. 'hull_lift:Zuw=-20,Muw=3'")
    ap.add_argument("--channels", default="nav", help="real | ahrs | nav | comma-separated channels")
    ap.add_argument("--maneuvers", default=",".join(DEFAULT_MANEUVERS), help=f"comma-separated, of {sorted(MANEUVERS)}")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--coefficient-error", type=float, default=0.0, help="relative, e.g. 0.1")
    ap.add_argument("--noise", type=float, default=None, help="scale factor on the realistic noise")
    ap.add_argument("--heading", choices=("wrapped", "unwrapped"), default="wrapped")
    ap.add_argument("--rates", default="10", help="Hz for every sensor, or 'logger'")
    ap.add_argument("--jitter", type=float, default=0.0, help="sample-time jitter std (s)")
    ap.add_argument("--heading-bias", default="0", help="rad, or 'random'")
    ap.add_argument("--no-holdout", action="store_true")
    a = ap.parse_args(argv)
    rates: float | str = a.rates if a.rates == "logger" else float(a.rates)
    bias: float | str = a.heading_bias if a.heading_bias == "random" else float(a.heading_bias)
    c = campaign(a.out, effects=a.effects, unknown=a.unknown, channels=a.channels, seed=a.seed,
                 coefficient_error=a.coefficient_error, maneuvers=[m for m in a.maneuvers.split(",") if m],
                 holdout=not a.no_holdout, noise=a.noise, heading=a.heading, rates=rates, jitter=a.jitter,
                 heading_bias=bias)
    print(json.dumps({"recordings": [str(p) for p in c.recordings], "holdout": [str(p) for p in c.holdout],
                      "truth": str(c.truth_path)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
