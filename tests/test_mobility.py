"""UAV mobility, eqs. (1a)-(1f) and the altitude floor: property tests on risjam.sim.mobility.step and BatchSim.

Feasibility is evaluated directly here from (1d)-(1f) and z >= z_min; nothing is taken from the code under test.
The (1d)-(1f) scaling tests run with the floor far below (``SC``), the floor tests with the shipped one (``SC_FLOOR``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from risjam.scenario import load_scenario
from risjam.sim import mobility
from risjam.sim.batch import BatchSim

SETTINGS = settings(max_examples=150, deadline=None)
SC = load_scenario(z_min_m=-1e7)  # no floor within reach: the (1d)-(1f) scaling alone
SC_FLOOR = load_scenario()
TOL = 1e-9


def speed(v):
    return math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)


def check_velocity(v, sc, tol=TOL):
    """(1e) and (1f) with relative tolerance tol."""
    s = speed(v)
    assert sc.v_min * (1 - tol) <= s <= sc.v_max * (1 + tol), s
    assert abs(float(v[2])) <= math.sin(sc.pitch_max_rad) * s * (1 + tol) + 1e-12, (v, s)


def exactly_feasible(v, sc, margin=0.0):
    """(1e), (1f) with no tolerance (margin > 0 demands strict interior)."""
    s = speed(v)
    return (sc.v_min * (1 + margin) <= s <= sc.v_max * (1 - margin)
            and abs(float(v[2])) <= math.sin(sc.pitch_max_rad) * s * (1 - margin))


@st.composite
def feasible_velocity(draw, sc=SC):
    """A velocity satisfying (1e)-(1f): speed in [V_min, V_max], |V_z| <= sin(ϑ)||V||, including boundary cases."""
    kind = draw(st.sampled_from(["interior", "vmin", "vmax", "pitch_up", "pitch_down", "near_vmin", "near_vmax",
                                 "near_pitch"]))
    az = draw(st.floats(0, 2 * math.pi))
    lim = sc.pitch_max_rad
    near = draw(st.floats(0.0, 0.6))  # within one slot's reach (A_max sqrt(3) delta ~ 0.35 m/s) of a boundary
    sp = {"vmin": sc.v_min, "vmax": sc.v_max, "near_vmin": sc.v_min + near,
          "near_vmax": sc.v_max - near}.get(kind, draw(st.floats(sc.v_min, sc.v_max)))
    el = {"pitch_up": lim, "pitch_down": -lim,
          "near_pitch": draw(st.sampled_from([-1, 1])) * (lim - near / sp)}.get(kind, draw(st.floats(-lim, lim)))
    el = max(-lim * (1 - 1e-12), min(lim * (1 - 1e-12), el))
    return np.array([sp * math.cos(el) * math.cos(az), sp * math.cos(el) * math.sin(az), sp * math.sin(el)])


big = st.floats(-1e6, 1e6, allow_nan=False)
requested_accel = st.one_of(
    st.tuples(big, big, big).map(np.array),
    st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)).map(np.array),
    st.sampled_from([[0, 0, 1e9], [0, 0, -1e9], [0, 0, 2.0], [0, 0, -2.0], [1e9, 0, 0], [-1e9, -1e9, 0], [0, 0, 0]])
    .map(lambda a: np.array(a, dtype=float)),
)


def assert_kinematics(q, v, a, q1, v1, sc):
    for i in range(3):
        q_ref = float(q[i]) + float(v[i]) * sc.delta + 0.5 * float(a[i]) * sc.delta ** 2
        v_ref = float(v[i]) + float(a[i]) * sc.delta
        assert abs(q1[i] - q_ref) <= 1e-12 * max(1.0, abs(q_ref)), (q1, q_ref)
        assert abs(v1[i] - v_ref) <= 1e-12 * max(1.0, abs(v_ref)), (v1, v_ref)
        assert abs(a[i]) <= sc.a_max * (1 + 1e-12)


@SETTINGS
@given(v=feasible_velocity(), a_req=requested_accel, q=st.tuples(*[st.floats(-300, 300)] * 3).map(np.array))
def test_step_keeps_constraints_and_kinematics(v, a_req, q):
    q1, v1, a = mobility.step(q[None, :], v[None, :], a_req[None, :], SC)
    q1, v1, a = q1[0], v1[0], a[0]
    check_velocity(v1, SC)
    assert_kinematics(q, v, a, q1, v1, SC)
    # the applied acceleration is the per-axis clipped request scaled by some s in [0, 1]
    clipped = np.array([max(-SC.a_max, min(SC.a_max, float(x))) for x in a_req])
    if np.any(clipped != 0):
        k = int(np.argmax(np.abs(clipped)))
        s = float(a[k] / clipped[k])
        assert -1e-12 <= s <= 1 + 1e-12
        np.testing.assert_allclose(a, s * clipped, rtol=0, atol=1e-12 * SC.a_max)
        # and s is the largest feasible one: no larger s' is exactly feasible (brute-force grid)
        for sp in np.linspace(s + 1e-6, 1.0, 200):
            if sp > s + 1e-6:
                assert not exactly_feasible(v + sp * clipped * SC.delta, SC), (s, sp)
    else:
        np.testing.assert_array_equal(a, 0.0)


def _largest_feasible_s_bruteforce(v, w, sc, grid=20001):
    """Largest s on a fine grid of [0, 1] with v + s w exactly feasible."""
    best = 0.0
    for s in np.linspace(0.0, 1.0, grid):
        if exactly_feasible(v + s * w, sc):
            best = s
    return best


BOUNDARY_CASES = [  # (velocity, requested acceleration): one slot crosses a boundary part-way
    ([39.9, 0.0, 0.0], [2.0, 0.0, 0.0]),  # speeding past V_max
    ([0.0, -39.95, 0.0], [1.0, -2.0, 0.5]),
    ([2.1, 0.0, 0.0], [-2.0, 0.0, 0.0]),  # slowing below V_min
    ([0.0, 2.05, 0.3], [0.0, -2.0, -2.0]),
    ([20.0 * math.cos(0.52), 0.0, 20.0 * math.sin(0.52)], [0.0, 0.0, 2.0]),  # just below the 30 deg climb limit
    ([20.0 * math.cos(0.52), 3.0, -20.0 * math.sin(0.52)], [-2.0, 0.0, -2.0]),  # ... and descent limit
    ([5.0 * math.cos(0.52), 0.0, 5.0 * math.sin(0.52)], [-2.0, 2.0, 2.0]),
]


@pytest.mark.parametrize("v,a_req", BOUNDARY_CASES)
def test_scaled_acceleration_is_the_largest_feasible(v, a_req):
    v, a_req = np.array(v), np.array(a_req)
    assert exactly_feasible(v, SC)
    w = a_req * SC.delta
    s_ref = _largest_feasible_s_bruteforce(v, w, SC)
    assert 0.0 < s_ref < 1.0  # the case really is a partial step
    _, v1, a = mobility.step(np.zeros((1, 3)), v[None, :], a_req[None, :], SC)
    s = a[0, 0] / a_req[0] if a_req[0] else a[0, 2] / a_req[2]
    np.testing.assert_allclose(a[0], s * a_req, rtol=0, atol=1e-12)
    assert s_ref - 1e-9 <= s <= s_ref + 1 / 20000 + 1e-9, (s, s_ref)
    check_velocity(v1[0], SC)


@SETTINGS
@given(v=feasible_velocity())
def test_zero_acceleration_returned_unchanged(v):
    q = np.array([[1.0, 2.0, 3.0]])
    q1, v1, a = mobility.step(q, v[None, :], np.zeros((1, 3)), SC)
    np.testing.assert_array_equal(a, 0.0)
    np.testing.assert_array_equal(v1[0], v)


@SETTINGS
@given(v=feasible_velocity(), a_req=st.tuples(*[st.floats(-2.0, 2.0)] * 3).map(np.array))
def test_feasible_request_applied_unscaled(v, a_req):
    assume(exactly_feasible(v + a_req * SC.delta, SC, margin=1e-7))
    _, v1, a = mobility.step(np.zeros((1, 3)), v[None, :], a_req[None, :], SC)
    np.testing.assert_array_equal(a[0], a_req)
    for i in range(3):
        assert abs(v1[0, i] - (v[i] + a_req[i] * SC.delta)) <= 1e-12 * max(1.0, abs(v[i]))


@pytest.mark.parametrize("a_req", [[0, 0, 1e9], [0, 0, -1e9], [1e9, 1e9, 1e9], [-2, -2, -2]])
def test_straight_up_down_from_start(a_req):
    """Push straight up/down (or all axes) for a full episode: the pitch and speed limits hold every slot."""
    sc = SC
    q, v = sc.q_start[None, :].copy(), sc.v_start[None, :].copy()
    for _ in range(300):
        q1, v1, a = mobility.step(q, v, np.array([a_req], float), sc)
        check_velocity(v1[0], sc)
        assert_kinematics(q[0], v[0], a[0], q1[0], v1[0], sc)
        q, v = q1, v1
    if a_req[2] > 0 and a_req[0] == 0:
        # with only vertical pull the UAV ends at the pitch limit (it cannot do better)
        assert abs(v[0, 2]) / speed(v[0]) > math.sin(sc.pitch_max_rad) * 0.999


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1.0, 1e3]),
       pitch=st.sampled_from([30.0, 5.0, 89.0]), vmin=st.sampled_from([2.0, 20.0]))
def test_batchsim_rollouts_respect_constraints(seed, scale, pitch, vmin):
    """Arbitrary (even out-of-box) actions over a full 300-slot episode, B = 4, several scenarios."""
    sc = SC_FLOOR.replace(ris=False, pitch_max_deg=pitch, v_min=vmin, v_start_speed=vmin,
                          v_start_heading="goal" if pitch > 10 else "x")
    rng = np.random.default_rng(seed)
    sim = BatchSim(sc)
    sim.reset([seed, seed + 1, seed + 2, seed + 3])
    q, v = np.tile(sc.q_start, (4, 1)), np.tile(sc.v_start, (4, 1))
    mode = rng.integers(0, 3)
    for t in range(sc.n_steps):
        if mode == 0:
            act = rng.uniform(-1, 1, (4, 3)) * scale
        elif mode == 1:
            act = np.tile([0.0, 0.0, rng.choice([-1.0, 1.0]) * scale], (4, 1))
        else:
            act = rng.choice([-1.0, 1.0], (4, 3)) * scale
        res = sim.step(act)
        for i in range(4):
            check_velocity(res.velocity[i], sc)
            assert_kinematics(q[i], v[i], res.acceleration[i], res.position[i], res.velocity[i], sc)
            assert res.position[i, 2] >= sc.z_min_m - 1e-9
            req = np.clip(act[i], -1, 1) * sc.a_max
            q_req = q[i] + v[i] * sc.delta + 0.5 * req * sc.delta**2
            v_req = v[i] + req * sc.delta
            if (exactly_feasible(v_req, sc, margin=1e-7)
                    and q_req[2] - sc.z_min_m > _continuous_margin(v_req, sc) + 1e-6):
                np.testing.assert_array_equal(res.acceleration[i], req)
        q, v = res.position, res.velocity
    assert res.done


# --- the altitude floor ------------------------------------------------------------------------------------------


def _pull_up_loss(v, sc):
    """Height lost by a naive slot loop that pitches V up at constant speed by A_max δ/||V|| per slot until level."""
    s = speed(v)
    h = math.hypot(float(v[0]), float(v[1]))
    p = math.atan2(float(v[2]), h)
    z, lowest = 0.0, 0.0
    while p < 0:
        p_next = min(0.0, p + sc.a_max * sc.delta / s)
        z += 0.5 * (s * math.sin(p) + s * math.sin(p_next)) * sc.delta
        lowest = min(lowest, z)
        p = p_next
    return -lowest


@settings(max_examples=200, deadline=None)
@given(v=feasible_velocity(SC_FLOOR))
def test_descent_margin_covers_the_pull_up_and_is_tight(v):
    """The envelope against a naive loop of the pull-up: enough height, and not more than one slot's worth extra."""
    need = float(mobility.descent_margin(v, SC_FLOOR.a_max, SC_FLOOR.delta))
    loss = _pull_up_loss(v, SC_FLOOR)
    if v[2] >= 0:
        assert need == 0.0
    else:
        assert loss <= need + 1e-12
        assert need - loss <= speed(v) * abs(float(v[2])) / speed(v) * SC_FLOOR.delta + SC_FLOOR.a_max * SC_FLOOR.delta**2


def _continuous_margin(v, sc):
    """s²(1 - cos p)/A_max + A_max δ²/2 written out from the pitch angle (an independent form of the envelope)."""
    s = speed(v)
    p = math.asin(float(v[2]) / s)
    return s * s * (1 - math.cos(p)) / sc.a_max + 0.5 * sc.a_max * sc.delta ** 2 if v[2] < -1e-9 else 0.0


def _adversary(kind, rng, t):
    if kind == "dive":
        return np.array([0.0, 0.0, -1e9])
    if kind == "dive_and_brake_late":
        return np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), -2.0 if t % 50 < 45 else 2.0])
    if kind == "slow_dive":
        return np.array([-2.0, -2.0, -2.0])  # descend while bleeding speed towards V_min
    return rng.uniform(-3, 3, 3) * rng.choice([1.0, 1e6])


@settings(max_examples=60, deadline=None)
@given(v=feasible_velocity(SC_FLOOR), height=st.floats(0.0, 150.0), seed=st.integers(0, 2**31),
       kind=st.sampled_from(["dive", "dive_and_brake_late", "slow_dive", "random"]),
       pitch=st.sampled_from([30.0, 60.0, 89.0]))
def test_adversarial_requests_never_cross_the_floor(v, height, seed, kind, pitch):
    """From any state inside the envelope, 400 adversarial slots: z >= z_min and (1a), (1c)-(1f) hold every slot."""
    sc = SC_FLOOR.replace(pitch_max_deg=pitch)
    assume(abs(float(v[2])) <= math.sin(sc.pitch_max_rad) * speed(v))
    q = np.array([[0.0, 0.0, sc.z_min_m + _continuous_margin(v, sc) + height]])
    v = v[None, :].copy()
    rng = np.random.default_rng(seed)
    for t in range(400):
        req = _adversary(kind, rng, t)
        q1, v1, a = mobility.step(q, v, req[None, :], sc)
        assert q1[0, 2] >= sc.z_min_m - 1e-9, (t, q1, v1)
        # still able to level out (1e-6 m: the code's margin formula and this one round differently at the edge)
        assert q1[0, 2] - sc.z_min_m >= _continuous_margin(v1[0], sc) - 1e-6
        check_velocity(v1[0], sc)
        assert_kinematics(q[0], v[0], a[0], q1[0], v1[0], sc)
        q, v = q1, v1


def test_full_descent_from_cruise_levels_out_above_ground():
    """Dive at V_max and the pitch limit from 150 m: it must level out, and not far above the floor (tight)."""
    sc = SC_FLOOR
    v = np.array([[40 * math.cos(sc.pitch_max_rad) * (1 - 1e-12), 0.0, -40 * math.sin(sc.pitch_max_rad)]])
    q = np.array([[0.0, 0.0, 150.0]])
    for _ in range(600):
        q, v, _ = mobility.step(q, v, np.array([[0.0, 0.0, -1e9]]), sc)
    assert sc.z_min_m <= q[0, 2] <= sc.z_min_m + 1.0
    assert abs(v[0, 2]) < 1e-6  # level flight just above the floor


def test_requests_far_above_the_floor_are_untouched():
    """Where the floor is out of reach the applied acceleration equals the floor-free model's."""
    rng = np.random.default_rng(3)
    q = np.column_stack([rng.uniform(-100, 100, 64), rng.uniform(-100, 100, 64), np.full(64, 500.0)])
    v = np.tile([10.0, 0.0, -2.0], (64, 1))
    req = rng.uniform(-2, 2, (64, 3))
    np.testing.assert_array_equal(mobility.step(q, v, req, SC_FLOOR)[2], mobility.step(q, v, req, SC)[2])


def test_scenario_rejects_a_start_or_goal_below_the_floor():
    from risjam.errors import RisjamError

    with pytest.raises(RisjamError, match="q_start"):
        load_scenario(z_min_m=10.0)
    with pytest.raises(RisjamError, match="q_goal"):
        load_scenario(q_goal=[100.0, 60.0, -5.0])


# ---------------------------------------------------------------------------------------------------------------------
# The compiled step against the vectorised numpy formulation of the same algorithm (written out here, independently:
# candidates {0, 1, roots} evaluated at once, bisection on whole arrays)
# ---------------------------------------------------------------------------------------------------------------------


def _np_feasible(v, sc, tol=1e-9):
    sp = np.linalg.norm(v, axis=-1)
    return (sp <= sc.v_max * (1 + tol)) & (sp >= sc.v_min * (1 - tol)) & (
        np.abs(v[..., 2]) <= np.sin(sc.pitch_max_rad) * sp * (1 + tol) + 1e-12)


def _np_roots(a, b, c):
    out = np.full(a.shape + (2,), np.nan)
    lin = np.abs(a) <= 1e-14 * (np.abs(b) + np.abs(c) + 1e-300)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        sq = np.sqrt(np.where(b * b - 4 * a * c >= 0, b * b - 4 * a * c, np.nan))
        out[:, 0] = np.where(lin, -c / b, (-b - sq) / (2 * a))
        out[:, 1] = np.where(lin, np.nan, (-b + sq) / (2 * a))
    return out


def _np_scale(v, w, sc):
    ww, vw, vv, s2 = np.sum(w * w, -1), np.sum(v * w, -1), np.sum(v * v, -1), np.sin(sc.pitch_max_rad) ** 2
    cand = np.concatenate([np.zeros((len(v), 1)), np.ones((len(v), 1)), _np_roots(ww, 2 * vw, vv - sc.v_max ** 2),
                           _np_roots(ww, 2 * vw, vv - sc.v_min ** 2),
                           _np_roots(w[:, 2] ** 2 - s2 * ww, 2 * (v[:, 2] * w[:, 2] - s2 * vw), v[:, 2] ** 2 - s2 * vv)], 1)
    valid = np.isfinite(cand) & (cand >= 0) & (cand <= 1)
    cand = np.where(valid, cand, 0.0)
    ok = _np_feasible(v[:, None, :] + cand[..., None] * w[:, None, :], sc) & valid
    ok[:, 0] = True
    return np.where(_np_feasible(v + w, sc), 1.0, np.max(np.where(ok, cand, 0.0), axis=1))


def _np_safe(q, v, sc):
    sp, horiz = np.linalg.norm(v, axis=-1), np.linalg.norm(v[..., :2], axis=-1)
    need = np.where(v[..., 2] < 0, (sp * sp - sp * horiz) / sc.a_max + 0.5 * sc.a_max * sc.delta ** 2, 0.0)
    return q[..., 2] - sc.z_min_m >= need - 1e-9


def _np_pull_up(v, sc):
    sp, horiz = np.linalg.norm(v, axis=-1), np.linalg.norm(v[:, :2], axis=-1)
    pitch = np.arctan2(v[:, 2], horiz)
    new = pitch + np.minimum(sc.a_max * sc.delta / sp, np.maximum(-pitch, 0.0))
    heading = np.where(horiz[:, None] > 0, v[:, :2] / np.where(horiz > 0, horiz, 1.0)[:, None], [1.0, 0.0])
    v_next = np.concatenate([heading * (sp * np.cos(new))[:, None], (sp * np.sin(new))[:, None]], axis=1)
    return np.where((pitch < 0)[:, None], (v_next - v) / sc.delta, 0.0)


def _np_step(q, v, a_req, sc):
    kin = lambda a: (q + v * sc.delta + 0.5 * a * sc.delta ** 2, v + a * sc.delta)  # noqa: E731
    a = np.clip(a_req, -sc.a_max, sc.a_max)
    a = _np_scale(v, a * sc.delta, sc)[:, None] * a
    a_up, lo, hi = _np_pull_up(v, sc), np.zeros(len(v)), np.ones(len(v))
    unsafe = ~_np_safe(*kin(a), sc)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        qn, vn = kin(mid[:, None] * a + (1 - mid[:, None]) * a_up)
        ok = _np_feasible(vn, sc) & _np_safe(qn, vn, sc)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    a = np.where(unsafe[:, None], lo[:, None] * a + (1 - lo[:, None]) * a_up, a)
    return (*kin(a), a)


@pytest.mark.parametrize("pitch", [30.0, 60.0])
def test_compiled_step_equals_the_vectorised_formulation(pitch):
    """Random states on and near the floor's envelope, requests up to 1e6 m/s²: the same slot to 1e-12."""
    sc = SC_FLOOR.replace(pitch_max_deg=pitch)
    rng = np.random.default_rng(int(pitch))
    n = 4000
    sp, el, az = rng.uniform(sc.v_min, sc.v_max, n), rng.uniform(-1, 1, n) * sc.pitch_max_rad, rng.uniform(0, 7, n)
    v = np.stack([sp * np.cos(el) * np.cos(az), sp * np.cos(el) * np.sin(az), sp * np.sin(el)], 1)
    need = np.array([_continuous_margin(x, sc) for x in v])
    q = np.stack([rng.uniform(-99, 99, n), rng.uniform(-99, 99, n), sc.z_min_m + need + rng.uniform(0, 1, n)], 1)
    a_req = rng.uniform(-3, 3, (n, 3)) * rng.choice([1.0, 1e6], (n, 1))
    ref = _np_step(q, v, a_req, sc)
    assert (~_np_safe(q + v * sc.delta, v, sc)).sum() > n // 20  # many rows really exercise the blend
    for got, want in zip(mobility.step(q, v, a_req, sc), ref):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------------------------------
# envelope_rule = "project": the feasible part of a request that breaks (1e)-(1f)
# ---------------------------------------------------------------------------------------------------------------------
SC_PROJECT = SC.replace(envelope_rule="project")
SC_PROJECT_FLOOR = SC_FLOOR.replace(envelope_rule="project")


def _nearest_feasible_bruteforce(u, sc):
    """The feasible velocity nearest to u by grid search over (speed, pitch, azimuth), zoomed in five times around
    the best grid point; nothing of the code's geometric argument (heading kept, pitch clamped first) is used."""
    lim = sc.pitch_max_rad
    lo, hi = np.array([sc.v_min, -lim, -math.pi]), np.array([sc.v_max, lim, math.pi])
    best = None
    for _ in range(6):
        g = [np.linspace(lo[k], hi[k], 61) for k in range(3)]
        sp, el, az = np.meshgrid(*g, indexing="ij")
        pts = np.stack([sp * np.cos(el) * np.cos(az), sp * np.cos(el) * np.sin(az), sp * np.sin(el)], -1)
        d = np.linalg.norm(pts - u, axis=-1)
        i = np.unravel_index(np.argmin(d), d.shape)
        best = (float(d[i]), pts[i])
        step = (hi - lo) / 60
        centre = np.array([g[0][i[0]], g[1][i[1]], g[2][i[2]]])
        lo = np.maximum(centre - 3 * step, [sc.v_min, -lim, -10.0])
        hi = np.minimum(centre + 3 * step, [sc.v_max, lim, 10.0])
    return best


PROJECTION_TARGETS = [[1.0, 0.5, 0.2], [0.3, -0.2, 5.0], [10.0, 3.0, 30.0], [-20.0, 1.0, -25.0], [50.0, 10.0, 5.0],
                      [30.0, 30.0, 60.0], [0.1, 0.0, -0.05], [-1.2, -1.0, 1.1], [1.9, 0.0, 0.0], [3.0, 2.0, 2.2]]


@pytest.mark.parametrize("u", PROJECTION_TARGETS)
def test_projection_is_the_nearest_feasible_velocity(u):
    u = np.array(u, dtype=float)
    got = mobility.project_velocity(u[None, :], np.array([[1.0, 0.0, 0.0]]), SC)[0]
    check_velocity(got, SC)
    ref_dist, _ = _nearest_feasible_bruteforce(u, SC)
    assert abs(float(np.linalg.norm(got - u)) - ref_dist) <= 1e-6 * max(1.0, ref_dist), (got, ref_dist)


@SETTINGS
@given(v=feasible_velocity(), a_req=requested_accel, q=st.tuples(*[st.floats(-300, 300)] * 3).map(np.array))
def test_project_keeps_constraints_and_kinematics(v, a_req, q):
    q1, v1, a = mobility.step(q[None, :], v[None, :], a_req[None, :], SC_PROJECT)
    check_velocity(v1[0], SC_PROJECT)
    assert_kinematics(q, v, a[0], q1[0], v1[0], SC_PROJECT)


def test_project_applies_a_feasible_request_as_scale_does():
    """Where the clipped request keeps (1e)-(1f) (and the floor is out of reach) the two rules apply the same."""
    rng = np.random.default_rng(7)
    n = 5000
    sp, el, az = rng.uniform(3, 39, n), rng.uniform(-0.45, 0.45, n), rng.uniform(0, 7, n)
    v = np.stack([sp * np.cos(el) * np.cos(az), sp * np.cos(el) * np.sin(az), sp * np.sin(el)], 1)
    q = np.tile([0.0, 0.0, 500.0], (n, 1))
    a_req = rng.uniform(-2, 2, (n, 3))
    ok = np.array([exactly_feasible(x, SC, margin=1e-6) for x in v + a_req * SC.delta])
    assert ok.mean() > 0.9
    for got, want in zip(mobility.step(q[ok], v[ok], a_req[ok], SC_PROJECT), mobility.step(q[ok], v[ok], a_req[ok], SC)):
        np.testing.assert_array_equal(got, want)


def _boundary_states(kind, n, rng, sc):
    """n feasible states on a boundary of the envelope with saturated (corner) requests: at V_min, at the pitch
    limit, or level at the floor."""
    az = rng.uniform(0, 2 * math.pi, n)
    if kind == "v_min":
        sp, el, z = np.full(n, sc.v_min), rng.uniform(-0.5, 0.5, n) * sc.pitch_max_rad, 500.0
    elif kind == "pitch":
        sp, el, z = rng.uniform(sc.v_min, sc.v_max, n), np.full(n, sc.pitch_max_rad * (1 - 1e-12)), 500.0
    else:
        sp, el, z = rng.uniform(sc.v_min, sc.v_max, n), np.zeros(n), sc.z_min_m
    v = np.stack([sp * np.cos(el) * np.cos(az), sp * np.cos(el) * np.sin(az), sp * np.sin(el)], 1)
    q = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, z)])
    return q, v, rng.choice([-sc.a_max, sc.a_max], (n, 3))


@pytest.mark.parametrize("kind", ["v_min", "pitch", "floor"])
def test_project_ends_the_dead_zone_of_scale(kind):
    """Corner requests on a boundary: "scale" applies nothing to a large share (the collapse's absorbing states),
    "project" to almost none, and what it applies goes the requested way (positive inner product), within (1d)-(1f)
    and the safe set."""
    rng = np.random.default_rng({"v_min": 1, "pitch": 2, "floor": 3}[kind])
    q, v, a_req = _boundary_states(kind, 4000, rng, SC_FLOOR)
    dead = lambda a: np.abs(a).max(axis=1) < 1e-9  # noqa: E731
    _, _, a_scale = mobility.step(q, v, a_req, SC_FLOOR)
    q1, v1, a_proj = mobility.step(q, v, a_req, SC_PROJECT_FLOOR)
    assert dead(a_scale).mean() > 0.3
    assert dead(a_proj).mean() < 0.05
    live = ~dead(a_proj)
    assert np.all(np.sum(a_proj[live] * a_req[live], axis=1) > 0)
    for i in range(len(v)):
        check_velocity(v1[i], SC_FLOOR)
        assert_kinematics(q[i], v[i], a_proj[i], q1[i], v1[i], SC_FLOOR)
    assert np.all(q1[:, 2] >= SC_FLOOR.z_min_m - 1e-12)
    assert np.all(mobility.safe(q1, v1, SC_FLOOR))


def _nearest_in_box_bruteforce(u, v, sc):
    """The velocity nearest to u that keeps (1e)-(1f) and the (1d) box |x - v| <= A_max δ: a 41³ grid over the box,
    zoomed in five times around the best feasible point (no use of the code's sphere-and-faces argument)."""
    h = sc.a_max * sc.delta
    lo, hi, best = v - h, v + h, None
    sin_p = math.sin(sc.pitch_max_rad)
    for _ in range(6):
        g = np.stack(np.meshgrid(*[np.linspace(lo[k], hi[k], 41) for k in range(3)], indexing="ij"), -1).reshape(-1, 3)
        sp = np.linalg.norm(g, axis=1)
        g = g[(sp >= sc.v_min) & (sp <= sc.v_max) & (np.abs(g[:, 2]) <= sin_p * sp)]
        d = np.linalg.norm(g - u, axis=1)
        i = int(np.argmin(d))
        if best is None or d[i] < best[0]:
            best = (float(d[i]), g[i])
        width = (hi - lo) / 10
        lo, hi = np.maximum(best[1] - width, v - h), np.minimum(best[1] + width, v + h)
    return best


# A state of the retrained DDPG N=40 seed 2 (results/sensitivity/envelope/): at V_min, requesting a corner that brakes
COLLAPSED_CORNER = (np.array([1.647, 1.133, 0.066]), np.array([-1.0, 1.0, -1.0]))


def test_project_turns_the_corner_where_the_alternating_projections_stall():
    """At V_min with a braking corner request the projections onto the envelope and the (1d) box creep towards the
    box's corner and stall outside the envelope; the step must still apply the nearest feasible target in the box
    (it applied 0.6 % of the request before the sphere-and-faces fallback)."""
    v, a = COLLAPSED_CORNER
    a = a * SC_PROJECT.a_max
    _, v1, a1 = mobility.step(np.array([[0.0, 0.0, 500.0]]), v[None, :], a[None, :], SC_PROJECT)
    u = v + a * SC_PROJECT.delta
    ref, _ = _nearest_in_box_bruteforce(u, v, SC_PROJECT)
    check_velocity(v1[0], SC_PROJECT)
    assert float(np.linalg.norm(v1[0] - u)) <= ref + 1e-9
    assert np.linalg.norm(a1[0]) > 0.5 * np.linalg.norm(a)


def test_project_is_the_nearest_feasible_target_in_the_box_at_v_min():
    """Braking corner requests at V_min (where 5 % of them stalled): the applied target V + a δ is the feasible point
    of the (1d) box nearest to the request, against the brute-force grid."""
    rng = np.random.default_rng(11)
    q, v, a_req = _boundary_states("v_min", 60, rng, SC_PROJECT)
    _, v1, _ = mobility.step(q, v, a_req, SC_PROJECT)
    u = v + a_req * SC_PROJECT.delta
    excess = [float(np.linalg.norm(v1[i] - u[i])) - _nearest_in_box_bruteforce(u[i], v[i], SC_PROJECT)[0]
              for i in range(len(v))]
    assert max(excess) <= 1e-6, max(excess)


@settings(max_examples=30, deadline=None)
@given(v=feasible_velocity(SC_FLOOR), height=st.floats(0.0, 150.0), seed=st.integers(0, 2**31),
       kind=st.sampled_from(["dive", "dive_and_brake_late", "slow_dive", "random"]))
def test_project_never_crosses_the_floor(v, height, seed, kind):
    """The floor's guarantee holds under "project" too: 400 adversarial slots from inside the envelope."""
    sc = SC_PROJECT_FLOOR
    q = np.array([[0.0, 0.0, sc.z_min_m + _continuous_margin(v, sc) + height]])
    v = v[None, :].copy()
    rng = np.random.default_rng(seed)
    for t in range(400):
        q1, v1, a = mobility.step(q, v, _adversary(kind, rng, t)[None, :], sc)
        assert q1[0, 2] >= sc.z_min_m - 1e-9, (t, q1, v1)
        assert q1[0, 2] - sc.z_min_m >= _continuous_margin(v1[0], sc) - 1e-6
        check_velocity(v1[0], sc)
        assert_kinematics(q[0], v[0], a[0], q1[0], v1[0], sc)
        q, v = q1, v1
