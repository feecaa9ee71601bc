"""The test-time collapse rule (``measures.frozen_flights``): on constructed flights and on the committed ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from risjam.stats.measures import frozen_flights

RESULTS = Path(__file__).resolve().parents[1] / "results"
#: the committed learned seeds that fly one of three identical flights (positions equal to 1e-3 m at every slot)
IDENTICAL = {("td3", 20, 3), ("ddpg", 20, 0), ("ddpg", 20, 1), ("ddpg", 40, 2), ("ddpg", 40, 3),  # (-147.5, -72.0, 12.9)
             ("ddpg", 20, 3), ("ddpg", 40, 1),  # (-89.7, -129.8, 70.7)
             ("ddpg", 40, 0), ("ddpg", 40, 4), ("td3-b1", 20, 3)}  # (-34.0, 39.2, 0.0)
#: frozen too, but each into a flight of its own: along the floor at a constant 6.48 and 14.59 m/s
FROZEN_UNIQUE = {("ddpg", 20, 2), ("td3", 40, 2)}


def _steps(flights: dict[tuple[str, int, int], np.ndarray], delta: float = 0.1) -> pd.DataFrame:
    rows = []
    for (algo, n, seed), q in flights.items():
        for k, (x, y, z) in enumerate(q):
            rows.append({"algo": algo, "n_elements": n, "seed": seed, "duration_s": 30.0, "nominal": True,
                         "episode": 0, "t": (k + 1) * delta, "x": x, "y": y, "z": z})
    return pd.DataFrame(rows)


def test_constant_velocity_is_frozen_and_a_steered_flight_is_not():
    t = np.arange(1, 301)[:, None] * 0.1
    creep = np.array([-200.0, -100.0, 5.0]) + t * np.array([2.0, 0.0, 0.0])  # V_min straight on: s = 0 every slot
    turn = np.hstack([50 * np.cos(t / 10), 50 * np.sin(t / 10), 5 + 0 * t])  # 0.5 m/s^2 of centripetal acceleration
    half = np.vstack([turn[:150], turn[149] + (t[:150] - t[0] + 0.1) * (turn[149] - turn[148]) / 0.1])
    df = frozen_flights(_steps({("td3", 20, 0): creep, ("td3", 20, 1): turn, ("td3", 20, 2): half,
                                ("td3", 20, 3): creep.copy()})).set_index("seed")
    assert df.frozen_share[0] == pytest.approx(1.0) and df.frozen_share[1] == 0.0
    assert df.frozen_share[2] == pytest.approx(149 / 298, abs=0.01)  # the second half: constant velocity
    assert df.collapsed.tolist() == [True, False, True, True]
    assert df.identical_to[0] == "td3 N=20 seed 3" and df.identical_to[1] == ""


def test_non_learned_systems_are_left_out():
    q = np.zeros((300, 3)) + np.arange(300)[:, None] * np.array([0.2, 0.0, 0.0])
    df = frozen_flights(_steps({("straight", 20, 0): q, ("baseline3", 20, 0): q, ("td3", 20, 0): q}))
    assert df.algo.tolist() == ["td3"]


@pytest.mark.skipif(not (RESULTS / "gathered.json").is_file(), reason="no committed results")
def test_committed_collapse_rule_names_the_identical_flights_and_no_steering_seed():
    """All 10 committed seeds that fly an identical flight are collapsed, and so are the 2 that froze into a flight of
    their own; the other 23 learned seeds steer (frozen share <= 0.38 against >= 0.80: a margin either side of 0.5)."""
    from risjam.storage.gather import gathered_table

    df = frozen_flights(gathered_table(RESULTS, "test_steps"))
    assert len(df) == 35
    key = list(zip(df.algo, df.n_elements, df.seed))
    named = {k for k, c in zip(key, df.collapsed) if c}
    assert named == IDENTICAL | FROZEN_UNIQUE
    assert {k for k, s in zip(key, df.identical_to) if s} == IDENTICAL
    shares = dict(zip(key, df.frozen_share))
    assert min(shares[k] for k in named) >= 0.8 and max(v for k, v in shares.items() if k not in named) <= 0.4
