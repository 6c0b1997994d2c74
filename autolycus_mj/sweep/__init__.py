"""Scale-out on Dask: training sweeps, diagnosis campaigns and design studies (``autolycus-mj sweep``).

Each sweep is a list of independent :class:`~autolycus_mj.sweep.runner.Task` s run by
:func:`~autolycus_mj.sweep.runner.run_tasks` on a local Dask cluster (default), a remote scheduler, or serially;
every finished task is written at once, so ``--resume`` continues a killed sweep. The kinds:

* :mod:`autolycus_mj.sweep.train` -- PPO over seeds x a hyperparameter grid (``training.train.train``);
* :mod:`autolycus_mj.sweep.diagnosis` -- random diagnosis campaigns, or many recorded campaign folders;
* :mod:`autolycus_mj.sweep.design` -- the thesis's design loop: vehicle-file quantities against maneuver figures.

Dask (``dask``, ``distributed``) is the optional ``sweep`` extra; ``--cluster serial`` runs without it.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SweepError", "SweepFolder", "Task", "run_tasks"]


def __getattr__(name: str) -> Any:  # lazy, so that `autolycus-mj --help` does not import numpy for this
    if name in __all__:
        from . import runner

        return getattr(runner, name)
    raise AttributeError(f"module 'autolycus_mj.sweep' has no attribute {name!r}")
