"""lm.Race: which of the competing fits of a diagnosis round stop, and why."""

from __future__ import annotations

import numpy as np

from autolycus_mj.identification._src.lm import Race


def test_a_start_far_above_the_best_start_of_its_candidate_stops_only_after_the_grace_iterations() -> None:
    race = Race(after=4, factor=1.5)
    race.post(1, 100.0, "current", np.array([0.05, 0.0]), np.array([0.05, 0.05]))
    race.post(2, 160.0, "current", np.array([0.09, 0.0]), np.array([0.05, 0.05]))  # 1.6x its candidate's best
    race.post(3, 10.0, "thruster_lag", np.array([1.0]), np.array([0.5]))  # another candidate, far better
    assert race.verdict(2, 3) is None  # before race.after iterations nothing stops
    why = race.verdict(2, 4)
    assert why is not None and "above 1.5x" in why
    assert race.verdict(1, 4) is None  # its candidate's best never stops, however far behind another candidate
    race.post(4, 149.0, "current", np.array([-0.09, 0.0]), np.array([0.05, 0.05]))
    assert race.verdict(4, 4) is None  # within the factor, another basin of its own candidate: goes on


def test_a_start_that_found_the_basin_of_a_better_start_of_its_candidate_stops() -> None:
    race = Race(after=4, factor=1.5, same=0.05)
    race.post(1, 100.0, "thruster_lag", np.array([1.00]), np.array([0.5]))
    race.post(2, 101.0, "thruster_lag", np.array([1.04]), np.array([0.5]))  # within 5 % of 1.00
    race.post(3, 102.0, "thruster_lag", np.array([1.20]), np.array([0.5]))  # 20 % away: its own basin
    race.post(4, 100.5, "thruster_deadtime", np.array([1.00]), np.array([0.5]))  # other candidate, same number
    why = race.verdict(2, 4)
    assert why is not None and "same basin" in why
    assert race.verdict(3, 4) is None
    assert race.verdict(4, 4) is None
    assert race.verdict(1, 4) is None  # the better of the two goes on
    # a parameter near zero is compared at the scale of its typical size (a current of 1 mm/s against 2 mm/s)
    race.post(5, 50.0, "current", np.array([0.001, 0.04]), np.array([0.05, 0.05]))
    race.post(6, 51.0, "current", np.array([0.002, 0.0405]), np.array([0.05, 0.05]))
    assert race.verdict(6, 4) is not None
    # off by default
    race2 = Race(after=4, factor=1.5)
    race2.post(1, 100.0, "thruster_lag", np.array([1.00]), np.array([0.5]))
    race2.post(2, 101.0, "thruster_lag", np.array([1.00]), np.array([0.5]))
    assert race2.verdict(2, 4) is None


def test_a_stopped_start_is_no_reference_for_others() -> None:
    race = Race(after=1, factor=1.5, same=0.05)
    race.post(1, 10.0, "a", np.array([1.0]), np.array([1.0]))
    race.post(2, 11.0, "a", np.array([1.01]), np.array([1.0]))
    race.post(3, 12.0, "a", np.array([1.02]), np.array([1.0]))
    assert race.verdict(2, 1) is not None  # same basin as 1
    assert race.verdict(3, 1) is not None  # same basin as 1 (not judged against the stopped 2 alone)
    race = Race(after=1, factor=1.5, same=0.05)
    race.post(2, 11.0, "a", np.array([1.0]), np.array([1.0]))
    race.post(3, 12.0, "a", np.array([1.01]), np.array([1.0]))
    race.stopped.add(2)
    assert race.verdict(3, 1) is None
