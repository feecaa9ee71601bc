"""The reward options (potential shaping, terminal penalty, the learner's γ) against closed forms and naive loops, the
Gymnasium env's view of them, and the return table of the committed flights (risjam.stats.returns)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env

import risjam.systems.training as tr
from risjam.errors import RisjamError
from risjam.profiles import get_profile
from risjam.scenario import load_scenario
from risjam.sim.batch import PAPER_REWARD, BatchSim, RewardOptions
from risjam.sim.env import RisUavEnv, register
from risjam.stats import returns as rt
from risjam.storage.gather import read_results
from risjam.storage.schema import RETURNS, TEST_STEPS, has_table, read_table, validate
from risjam.systems.td3 import LEARNER_OPTIONS, TD3Config, config_for

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
HAVE_RESULTS = (RESULTS / "gathered.json").is_file()
SC = load_scenario({"n_x": 2, "n_y": 2})  # N = 4, the paper's T_w = 300 slots


def fixed_flight(options: RewardOptions | None, sc=SC, key=(4, 2)):
    """One flight of fixed (seeded) actions: per slot t = 1..T_w the reward, the rate and d_t from the position."""
    sim = BatchSim(sc, reward=options)
    sim.reset([key])
    acts = np.random.default_rng(7).uniform(-1, 1, (sc.n_steps, 1, sim.action_dim))
    res = [sim.step(a) for a in acts]
    reward = np.array([r.reward[0] for r in res])
    rate = np.array([r.rate[0] for r in res])
    d = np.array([math.dist(r.position[0], sc.q_goal) for r in res])  # an independent norm
    return reward, rate, d


# --- the reward's arithmetic on a fixed flight ------------------------------------------------------------------------


def test_paper_reward_is_eq_reward_unchanged():
    """Default, explicit paper options and the equation written out agree bit for bit (the paper's numbers stay)."""
    r0, rate, d = fixed_flight(None)
    r1, *_ = fixed_flight(PAPER_REWARD)
    np.testing.assert_array_equal(r0, r1)
    d_prev = np.r_[math.dist(SC.q_start, SC.q_goal), d[:-1]]
    np.testing.assert_allclose(r0, rate + SC.zeta * (d_prev - d), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("gamma", [0.99, 0.997, 1.0])
def test_discounted_shaping_sums_to_the_closed_forms(gamma):
    """Σ_{t=1}^{T_w} γ^{t-1} (r_t - R_U^t) by a naive loop: ζ d_0 - γ^{T_w} ζ d_{T_w} for "potential";
    ζ d_0 - ζ (1 - γ) Σ_{t=1}^{T_w-1} γ^{t-1} d_t - ζ γ^{T_w-1} d_{T_w} for "paper"."""
    zeta, d0, tw = SC.zeta, math.dist(SC.q_start, SC.q_goal), SC.n_steps
    for shaping in ("potential", "paper"):
        reward, rate, d = fixed_flight(RewardOptions(shaping, gamma))
        total = 0.0
        for t in range(1, tw + 1):
            total += gamma ** (t - 1) * (reward[t - 1] - rate[t - 1])
        if shaping == "potential":
            expect = zeta * d0 - gamma ** tw * zeta * d[-1]
        else:
            middle = 0.0
            for t in range(1, tw):
                middle += gamma ** (t - 1) * d[t - 1]
            expect = zeta * d0 - zeta * (1 - gamma) * middle - zeta * gamma ** (tw - 1) * d[-1]
        assert abs(total - expect) <= 1e-9 * zeta * d0, (shaping, total, expect)
    if gamma < 1:  # the two differ by the per-slot penalty, which is far from zero on this flight
        assert abs(total - (zeta * d0 - gamma ** tw * zeta * d[-1])) > 1.0


def test_terminal_penalty_falls_on_the_last_slot_only():
    w, gamma = 12.5, 0.997
    plain, rate, d = fixed_flight(RewardOptions("potential", gamma))
    pen, *_ = fixed_flight(RewardOptions("potential", gamma, w))
    np.testing.assert_array_equal(pen[:-1], plain[:-1])
    assert pen[-1] == pytest.approx(plain[-1] - w * d[-1], rel=1e-12, abs=1e-9)
    total = sum(gamma ** (t - 1) * (pen[t - 1] - rate[t - 1]) for t in range(1, SC.n_steps + 1))
    d0, tw = math.dist(SC.q_start, SC.q_goal), SC.n_steps
    assert total == pytest.approx(SC.zeta * d0 - gamma ** (tw - 1) * (gamma * SC.zeta + w) * d[-1], rel=1e-10)


@pytest.mark.parametrize("bad,match", [({"shaping": "linear"}, "shaping must be one of"),
                                       ({"gamma": 1.5}, "gamma must lie in"),
                                       ({"terminal_penalty": -1.0}, "terminal_penalty must be a number >= 0"),
                                       ({"terminal_penalty": "x"}, "terminal_penalty must be a number")])
def test_reward_options_refuse_bad_values(bad, match):
    with pytest.raises(RisjamError, match=match):
        RewardOptions(**bad)


# --- the learner options ----------------------------------------------------------------------------------------------


def test_options_off_by_default_and_a_config_without_them_is_the_papers():
    cfg = TD3Config()
    assert (cfg.shaping, cfg.terminal_penalty) == ("paper", 0.0) and cfg.reward_options == PAPER_REWARD
    assert LEARNER_OPTIONS["shaping"] == "paper" and LEARNER_OPTIONS["terminal_penalty"] == 0.0
    assert not {"shaping", "terminal_penalty"} & set(cfg.to_dict())
    committed = RESULTS / "runs" / "td3-N20" / "config.json"
    if committed.is_file():  # a committed run's recorded hyperparameters read back as the paper's reward
        hp = json.loads(committed.read_text())["hyperparameters"]
        assert TD3Config.from_overrides(hp).reward_options == PAPER_REWARD


def test_gamma_flows_into_the_potential_and_the_options_into_the_trained_sim(monkeypatch, tmp_path):
    hp = {"gamma": "0.997", "shaping": "potential", "clock": "true", "terminal": "true", "terminal_penalty": "30",
          "batch_size": "8"}
    cfg = config_for("td3", hp)
    assert cfg.reward_options == RewardOptions("potential", 0.997, 30.0)
    assert {"shaping": "potential", "terminal_penalty": 30.0}.items() <= cfg.to_dict().items()
    seen = []
    real = tr.make_sim

    def spy(algo, sc, **kw):
        sim = real(algo, sc, **kw)
        seen.append(sim.reward_options)
        return sim

    monkeypatch.setattr(tr, "make_sim", spy)
    sc = SC.replace(horizon_s=2.0)
    prof = get_profile("smoke").replace(episodes=1, seeds=(0,), warmup_steps=1000)
    tr.train("baseline2", sc, prof, tmp_path, hp_overrides=hp, progress=False)
    assert seen == [RewardOptions("potential", 0.997, 30.0)]
    assert json.loads((tmp_path / "baseline2-N4" / "config.json").read_text())["hyperparameters"]["shaping"] == \
        "potential"


def test_learner_refuses_a_terminal_penalty_without_a_terminal_state():
    with pytest.raises(RisjamError, match="terminal_penalty needs terminal=true"):
        config_for("td3", {"clock": "true", "terminal_penalty": "30"})
    with pytest.raises(RisjamError, match="hyperparameter shaping must be one of"):
        config_for("ddpg", {"shaping": "potentiel"})
    with pytest.raises(RisjamError, match="hyperparameter terminal_penalty must be a number >= 0"):
        config_for("td3", {"clock": "true", "terminal": "true", "terminal_penalty": "-1"})


# --- the Gymnasium env (BYOA) -----------------------------------------------------------------------------------------

ALIGNED_ENV = {"shaping": "potential", "gamma": 0.997, "terminal_penalty": 30.0, "terminal": True, "clock": True}


def test_env_takes_the_aligned_reward_and_ends_in_a_terminal_state():
    register()
    env = gym.make("risjam/RisUav-v0", n_x=2, n_y=2, **ALIGNED_ENV)
    check_env(env.unwrapped, skip_render_check=True)
    sc = env.unwrapped.scenario
    sim = BatchSim(sc, clock=True, reward=RewardOptions("potential", 0.997, 30.0))
    env.reset(seed=11)
    sim.reset([11])
    acts = np.random.default_rng(1).uniform(-1, 1, (sc.n_steps, sim.action_dim))
    for s, a in enumerate(acts):
        _, r, term, trunc, info = env.step(a.astype(np.float32))
        ref = sim.step(a.astype(np.float32).astype(np.float64)[None])
        assert r == ref.reward[0]
        assert (term, trunc) == (s == sc.n_steps - 1, False)
    assert info["distance_to_goal"] == pytest.approx(math.dist(ref.position[0], sc.q_goal))  # d_{T_w}
    plain = gym.make("risjam/RisUav-v0", n_x=2, n_y=2)  # the default stays the paper's: eq-reward, truncation
    assert plain.unwrapped.sim.reward_options == PAPER_REWARD and not plain.unwrapped.terminal


@pytest.mark.parametrize("kw,match", [({"terminal": True}, "terminal=True needs clock=True"),
                                      ({"clock": True, "terminal_penalty": 5.0}, "terminal_penalty needs terminal=True"),
                                      ({"shaping": "bogus"}, "shaping must be one of"),
                                      ({"shaping": "potential", "gamma": -0.1}, "gamma must lie in")])
def test_env_refuses_nonsensical_combinations(kw, match):
    with pytest.raises(RisjamError, match=match):
        RisUavEnv(SC, **kw)


# --- the return table -------------------------------------------------------------------------------------------------


def naive_return(rate, d, d0, zeta, shaping, gamma, w):
    """Σ_{t=1}^{T_w} γ^{t-1} r_t written out slot by slot (the paper's or the potential's distance term)."""
    total, prev = 0.0, d0
    for t in range(1, len(rate) + 1):
        step = zeta * (prev - d[t - 1]) if shaping == "paper" else zeta * (prev - gamma * d[t - 1])
        r = rate[t - 1] + step - (w * d[t - 1] if t == len(rate) else 0.0)
        total += gamma ** (t - 1) * r
        prev = d[t - 1]
    return total


def _toy_steps(n_slots=50, episodes=2):
    rng = np.random.default_rng(3)
    rows = []
    for ep in range(episodes):
        d = 300.0 - np.cumsum(rng.uniform(0, 8, n_slots))
        for k in range(n_slots):
            rows.append({"algo": "td3", "n_elements": 20, "seed": 1, "duration_s": 30.0, "jammer_x": -25.0,
                         "jammer_y": -25.0, "nominal": True, "episode": ep, "t": (k + 1) * 30.0 / n_slots,
                         "x": 0.0, "y": 0.0, "z": 0.0, "rate": rng.uniform(0, 5), "distance_to_goal": d[k]})
    return validate(pd.DataFrame(rows).sample(frac=1, random_state=0), TEST_STEPS)  # shuffled rows


def test_return_computation_equals_a_naive_loop_on_a_toy_flight():
    steps = _toy_steps()
    flights = rt.flight_returns(steps, d0=310.0, zeta=30.0)
    assert len(flights) == 2 * 4
    for _, row in flights.iterrows():
        f = steps[steps.episode == row.episode].sort_values("t")
        expect = naive_return(f.rate.to_numpy(), f.distance_to_goal.to_numpy(), 310.0, 30.0, row.shaping, row.gamma,
                              row.terminal_penalty)
        assert row.episode_return == pytest.approx(expect, rel=1e-12)
        assert row.rate_return == pytest.approx(sum(row.gamma ** k * r for k, r in enumerate(f.rate)), rel=1e-12)
    table = validate(rt.return_table(flights), RETURNS)
    assert set(table.reward) == {"paper", "aligned"} and (table.episodes == 2).all()


def test_an_incomplete_flight_is_refused():
    steps = _toy_steps()
    with pytest.raises(RisjamError, match="episode 1: slots are not"):
        rt.flight_returns(steps[~((steps.episode == 1) & (steps.t < 1.0))], d0=310.0, zeta=30.0)


@pytest.fixture(scope="module")
def committed():
    if not HAVE_RESULTS:
        pytest.skip("no committed results")
    tabs = read_results(RESULTS, ["test_steps"])
    steps = tabs["test_steps"]
    d0, zeta = rt.run_distance0(json.loads((RESULTS / "runs" / "baseline3-N20" / "config.json").read_text()))
    return steps, d0, zeta


def test_return_of_a_committed_flight_equals_a_naive_loop(committed):
    steps, d0, zeta = committed
    one = steps[(steps.algo == "baseline3") & steps.nominal & (steps.duration_s == 30.0) & (steps.episode == 0)]
    one = one.sort_values("t")
    flights = rt.flight_returns(one, d0, zeta)
    assert len(one) == 300 and len(flights) == 4
    for _, row in flights.iterrows():
        expect = naive_return(one.rate.to_numpy(), one.distance_to_goal.to_numpy(), d0, zeta, row.shaping, row.gamma,
                              row.terminal_penalty)
        assert row.episode_return == pytest.approx(expect, rel=1e-12)


def _flights_at_30(committed):
    steps, d0, zeta = committed
    return rt.flight_returns(steps[steps.duration_s == 30.0], d0, zeta)


def test_under_the_aligned_reward_the_rate_optimal_plan_outscores_every_committed_flight(committed):
    """Episode by episode (the same fading for every system) at T = 30 s: Baseline 3 beats every straight and learned
    flight under the aligned reward, discounted at 0.997 and undiscounted; under the paper's discounted reward it
    does not (Baseline 1 beats it: the gap of issue #30)."""
    flights = _flights_at_30(committed)
    for reward, gamma, first in (("aligned", 0.997, True), ("aligned", 1.0, True), ("paper", 0.99, False)):
        f = flights[(flights.reward == reward) & np.isclose(flights.gamma, gamma)]
        plan = f[f.algo == "baseline3"].set_index("episode").episode_return
        others = f[f.algo != "baseline3"]
        assert len(plan) == 3 and len(others[["algo", "n_elements"]].drop_duplicates()) == 10
        best = others.groupby("episode").episode_return.max()
        assert bool((plan > best).all()) == first, (reward, gamma, plan.to_dict(), best.to_dict())


@pytest.mark.numeric
def test_return_table_reproduces_the_measured_returns():
    """The issue's measured numbers (ζ = 30, T = 30 s, 3 trajectory episodes per seed), rounded to units, on the
    seeds they were measured on (0-4: seeds 5-9 of four systems came later)."""
    if not HAVE_RESULTS:
        pytest.skip("no committed results")
    flights = rt.compute(RESULTS)
    s = rt.summary(flights[flights.seed < 5])
    get = lambda algo, n, reward, gamma, col="mean": float(s[(s.algo == algo) & (s.n_elements == n) & (s.reward == reward)  # noqa: E731
                                                             & np.isclose(s.gamma, gamma)][col].iloc[0])
    measured = {("baseline3", 20): 3428, ("td3", 20): 3209, ("baseline1", 0): 3842, ("baseline2", 20): 3809,
                ("td3", 40): 3486, ("straight", 20): 2977, ("straight-cophase", 20): 2981}
    for (algo, n), value in measured.items():
        assert get(algo, n, "paper", 0.99) == pytest.approx(value, abs=0.5), algo
    assert get("baseline3", 20, "paper", 1.0) == pytest.approx(11151, abs=0.5)
    assert get("td3", 20, "paper", 1.0) == pytest.approx(8779, abs=0.5)
    assert get("td3", 20, "paper", 0.99, "seed_max") == pytest.approx(3883.3, abs=0.05)  # best seed (its mean)


@pytest.mark.numeric
def test_committed_return_table_is_up_to_date():
    path = RESULTS / "returns.csv"
    if not has_table(path):
        pytest.skip("no committed returns.csv")
    committed, fresh = read_table(path, RETURNS), rt.compute(RESULTS)
    pd.testing.assert_frame_equal(committed.drop(columns=["episode_return", "rate_return", "mean_rate",
                                                          "final_distance"]),
                                  fresh.drop(columns=["episode_return", "rate_return", "mean_rate", "final_distance"]))
    for col in ("episode_return", "rate_return", "mean_rate", "final_distance"):
        np.testing.assert_allclose(committed[col], fresh[col], rtol=1e-9, atol=1e-9)
