"""Gust profiles: lookup at switches, JSON form, and the scenarios' statistics."""
import numpy as np
import pytest

from mavguide.model.gusts import MEAN_GUST_DURATION, GustProfile, generate_gusts


def test_lookup_before_at_and_after_switches():
    g = GustProfile([1.0, 3.0], [[1, 0], [2, 0], [3, 0]])
    t = np.array([0.0, 1.0, 1.0, 2.0, 3.0, 3.0, 10.0])
    left = np.array([False, True, False, False, True, False, False])
    assert g.at(t, left)[:, 0].tolist() == [1, 1, 2, 2, 2, 3, 3]
    assert g.at(t)[:, 0].tolist() == [1, 2, 2, 2, 3, 3, 3]
    assert g.switches_between(0.5, 3.0).tolist() == [1.0]


def test_a_steps_ends_take_the_gusts_of_the_array_lookup():
    """One step at a time (the closed loop's observer): the step's gust at each end, as the lookup of
    both times at once with ``left=[False, True]``, also for ends on a switch and outside the switches."""
    g = generate_gusts("any", seed=7)
    rng = np.random.default_rng(2)
    on_switches = np.concatenate([g.t, g.t - 0.02, g.t + 0.02, [-1.0, 0.0, 1e3]])
    starts = np.concatenate([rng.uniform(-1.0, g.t[-1] + 5.0, 500), on_switches])
    for t_start, t_end in zip(starts, starts + 0.02, strict=True):
        expected = g.at(np.array([t_start, t_end]), np.array([False, True]))
        assert np.array_equal(g.ends(t_start, t_end), expected), (t_start, t_end)
        for left in (False, True):
            assert g.row(t_start, left) == g.index(np.array([t_start]), np.array([left]))[0]
    for t_start in g.t[:5]:  # a step from one switch to the next
        expected = g.at(np.array([t_start, t_start]), np.array([False, True]))
        assert np.array_equal(g.ends(t_start, t_start), expected)


def test_shifted_profile_starts_its_clock_later():
    g = GustProfile([1.0, 3.0], [[1, 0], [2, 0], [3, 0]])
    s = g.shifted(2.0)
    assert s.t.tolist() == [1.0] and s.w[:, 0].tolist() == [2, 3]
    for t in (0.0, 0.5, 1.5, 5.0):
        assert s.at(t)[0] == g.at(t + 2.0)[0]


def test_json_round_trip_and_bad_input():
    g = generate_gusts("any", seed=4)
    back = GustProfile.from_dict(g.to_dict())
    assert np.array_equal(back.t, g.t) and np.array_equal(back.w, g.w)
    for bad in ({"t": [1]}, {"t": [1.0], "w": [[0, 0]]}, {"t": [2.0, 1.0], "w": [[0, 0]] * 3},
                {"t": ["x"], "w": [[0, 0], [1, 1]]}, {"t": [1.0], "w": [[0, 0], [float("nan"), 1]]}, [1, 2]):
        with pytest.raises(ValueError):
            GustProfile.from_dict(bad)


def test_same_seed_same_gusts_other_seed_other_gusts():
    a, b, c = generate_gusts("any", 7), generate_gusts("any", 7), generate_gusts("any", 8)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.w, b.w)
    assert not np.array_equal(a.w[:3], c.w[:3])
    assert generate_gusts("none", 1).is_calm
    with pytest.raises(ValueError):
        generate_gusts("sideways", 1)


def test_scenario_statistics_over_many_seeds():
    uni = [generate_gusts("uni", s) for s in range(300)]
    anyd = [generate_gusts("any", s) for s in range(300)]
    durations = np.concatenate([np.diff(g.t) for g in uni])
    assert durations.mean() == pytest.approx(MEAN_GUST_DURATION, rel=0.05)
    wu = np.concatenate([g.w for g in uni])
    assert wu[:, 0].min() >= 0 and wu[:, 0].max() <= 10 and np.all(wu[:, 1] == 0)
    assert wu[:, 0].mean() == pytest.approx(5.0, abs=0.15)
    wa = np.concatenate([g.w for g in anyd])
    assert np.all(np.abs(wa) <= 10)
    assert wa.mean(axis=0) == pytest.approx([0, 0], abs=0.2)
    assert wa.var(axis=0) == pytest.approx([100 / 3, 100 / 3], rel=0.05)
    # Independent components (random direction).
    assert abs(np.corrcoef(wa[:, 0], wa[:, 1])[0, 1]) < 0.05
