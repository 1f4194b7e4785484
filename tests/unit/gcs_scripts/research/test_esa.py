"""The ESA core (gcs_scripts/research/esa.py): finds optima of known functions, is repeatable, follows its rules."""
import json

import numpy as np
import pytest

from gcs_scripts.research import esa

ENV = esa.Environment("phi", (0.2, 0.2), (10.0, 10.0), (0.2, 0.2), 0.08)


def two_peaks(p: np.ndarray) -> np.ndarray:
    """Global peak 10 at (7, 2.5), a local one of 6 at (2, 8)."""
    g = 10.0 * np.exp(-((p - [7.0, 2.5]) ** 2).sum(axis=1) / 2.0)
    loc = 6.0 * np.exp(-((p - [2.0, 8.0]) ** 2).sum(axis=1) / 2.0)
    return g + loc


def test_finds_the_global_peak_of_a_known_function():
    state = esa.search(ENV, esa.EsaParams(), two_peaks, np.random.default_rng(0), max_iter=40)
    assert np.allclose(state.best_pos, [7.0, 2.5], atol=0.1)
    assert state.best_fit > 9.98
    # The herd is denser at the global peak than uniform (pi / 96 of the box within 1 of it)
    # and than at the local peak.
    near = np.linalg.norm(state.herd.pos - [7.0, 2.5], axis=1) < 1.0
    near_local = np.linalg.norm(state.herd.pos - [2.0, 8.0], axis=1) < 1.0
    assert near.mean() > 6 * np.pi / 96 and near.sum() > near_local.sum()


def test_finds_an_optimum_on_the_border_of_an_anisotropic_box():
    """z's environment: c in [1, 20] by 0.5, k in [30, 200] by 5; optimum at k = 200."""
    env = esa.Environment("z", (1.0, 30.0), (20.0, 200.0), (0.5, 5.0), 0.3)
    fn = lambda p: 1.0 / (((p[:, 0] - 12.0) / 19) ** 2 + ((p[:, 1] - 200.0) / 170) ** 2 + 0.1)  # noqa: E731
    state = esa.search(env, esa.EsaParams(), fn, np.random.default_rng(0), max_iter=40)
    assert abs(state.best_pos[0] - 12.0) < 0.3 and state.best_pos[1] > 197.0


def test_same_seed_same_run_other_seed_other_run():
    runs = [esa.search(ENV, esa.EsaParams(), two_peaks, np.random.default_rng(s), max_iter=15) for s in (5, 5, 6)]
    a, b, c = (json.dumps(esa.state_to_dict(r)) for r in runs)
    assert a == b
    assert a != c


def test_state_round_trips_through_plain_data():
    rng = np.random.default_rng(1)
    s = esa.init(ENV, esa.EsaParams(), rng)
    for _ in range(3):
        s = esa.tell(s, two_peaks(esa.ask(s)), ENV, esa.EsaParams(), rng)
    again = esa.state_from_dict(esa.state_to_dict(s))
    assert json.dumps(esa.state_to_dict(again)) == json.dumps(esa.state_to_dict(s))
    assert np.array_equal(esa.ask(again), esa.ask(s))


def _state(herd_pos, herd_fit, herd_health, pack_pos=(), pack_health=(), herd_age=None):
    n = len(herd_pos)
    herd = esa.Animals.new(np.arange(n), herd_pos, 100.0, fit=herd_fit)
    herd = esa.Animals(herd.id, herd.pos, np.array(herd_health, float),
                       np.zeros(n, np.int64) if herd_age is None else np.array(herd_age), herd.fit, herd.target)
    pack = esa.Animals.new(np.arange(n, n + len(pack_pos)), np.array(pack_pos, float).reshape(-1, 2), 100.0)
    pack = esa.Animals(pack.id, pack.pos, np.array(pack_health, float), pack.age, pack.fit, pack.target)
    return esa.EnvState(herd, pack, herd.pos.copy(), 100, 1, np.zeros(2), -np.inf, False)


def test_herbivore_rules_eat_breed_starve_age():
    p = esa.EsaParams(eps_f=5.0)
    # 0 improves (4 -> 6): eats x3 and breeds; 1 gets worse below EpsF: x0.98, no baby;
    # 2 gets worse but above EpsF: eats anyway, no baby; 3 dies of age on its 10th move,
    # after breeding (it improved).
    s = _state([[1, 1], [3, 3], [5, 5], [8, 8]], [4.0, 4.0, 8.0, 1.0], [100, 100, 100, 100],
               herd_age=[0, 0, 0, 9])
    out = esa.tell(s, [6.0, 3.0, 7.0, 2.0], ENV, p, np.random.default_rng(0))
    assert list(out.herd.id) == [0, 1, 2, 100, 101]        # 3 died; babies of 0 and 3, fittest first
    assert np.allclose(out.herd.health, [300.0, 98.0, 300.0, 100.0, 100.0])
    assert np.allclose(out.herd.pos[4], [8, 8]) and out.herd.fit[4] == 2.0
    assert np.allclose(out.herd.pos[3], [1, 1]) and out.herd.fit[3] == 6.0 and out.herd.age[3] == 0
    assert out.best_fit == 7.0 and np.allclose(out.best_pos, [5, 5])
    # Starving below the death health kills.
    s = _state([[1, 1], [2, 2], [3, 3], [4, 4], [5, 5]], [4.0] * 5, [10.1, 100, 100, 100, 100])
    out = esa.tell(s, [0.5] * 5, ENV, esa.EsaParams(), np.random.default_rng(0))
    assert 0 not in out.herd.id and len(out.herd) == 4


def test_predation_weaker_prey_is_eaten_healthier_escapes_and_is_followed():
    p = esa.EsaParams(carnivores=2, escape_steps=3.0)
    rng = np.random.default_rng(0)
    herd = [[2.0, 2.0], [8.0, 8.0]] + [[5.0, 0.2 + 0.5 * i] for i in range(4)]
    # Prey 0 (health 50 after starving to 49) next to carnivore 6 (health 100): eaten, a cub is born.
    # Prey 1 (health 100 -> 300, it eats) next to carnivore 7 (100): escapes, injured x0.8.
    s = _state(herd, [4.0] * 6, [50, 100, 100, 100, 100, 100], pack_pos=[[2.0, 2.0], [8.0, 8.0]],
               pack_health=[100, 100])
    s = esa.EnvState(s.herd, s.pack, s.proposal, s.next_id, s.iteration, s.best_pos, s.best_fit, s.done)
    # Carnivores move before attacking; put them on their prey with zero-size steps.
    env = esa.Environment("phi", (0.2, 0.2), (10.0, 10.0), (1e-9, 1e-9), 0.08)
    fit = [0.5, 5.0, 4.0, 4.0, 4.0, 4.0]
    out = esa.tell(s, fit, env, p, rng)
    assert 0 not in out.herd.id                                # eaten
    assert np.isclose(out.herd.health[out.herd.id == 1][0], 300.0 * 0.8)
    assert np.linalg.norm(out.herd.pos[out.herd.id == 1][0] - [8.0, 8.0]) > 2e-9  # it jumped away
    assert len(out.pack) == 3                                   # the cub
    assert np.allclose(out.pack.health[:2], [120.0, 80.0])      # ate x1.2; hungry x0.8
    assert out.pack.target[1] == 1 and out.pack.target[0] == -1  # follows the prey that escaped


def test_exhausted_below_minimum_population():
    s = _state([[1, 1], [2, 2], [3, 3], [4, 4]], [4.0] * 4, [100] * 4, herd_age=[9, 9, 0, 0])
    out = esa.tell(s, [3.0] * 4, ENV, esa.EsaParams(), np.random.default_rng(0))
    assert out.done and len(esa.ask(out)) == 0
    with pytest.raises(ValueError):
        esa.tell(out, [], ENV, esa.EsaParams(), np.random.default_rng(0))


def test_bad_environment_and_parameters_are_refused():
    with pytest.raises(ValueError, match="lower bound above upper"):
        esa.Environment("z", (5.0, 30.0), (1.0, 200.0), (0.5, 5.0), 0.3)
    with pytest.raises(ValueError, match="finite"):
        esa.Environment("z", (1.0, float("nan")), (20.0, 200.0), (0.5, 5.0), 0.3)
    with pytest.raises(ValueError):
        esa.EsaParams(aug_a=float("nan"))
    with pytest.raises(ValueError, match="max_herd"):
        esa.EsaParams(herbivores=100, max_herd=80)
