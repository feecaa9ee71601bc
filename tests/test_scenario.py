"""Scenario defaults equal the paper (Sec. V, Table I), validation names the key, override paths agree."""

from __future__ import annotations

import math

import numpy as np
import pytest

from risjam.errors import RisjamError
from risjam.scenario import load_scenario


@pytest.fixture(scope="module")
def sc():
    return load_scenario()


# --- defaults = the paper ---------------------------------------------------------------------------------------

PAPER_VECTORS = {
    "q_jammer": [-25.0, -25.0, 0.0],
    "q_start": [-200.0, -100.0, 5.0],
    "q_goal": [100.0, 60.0, 50.0],
    "q_ris": [50.0, 50.0, 30.0],
    "q_bs": [0.0, 0.0, 0.0],
}

PAPER_SCALARS = {
    "n_x": 5,
    "n_y": 4,
    "n_elements": 20,
    "spacing_wavelengths": 0.5,
    "v_max": 40.0,
    "v_min": 2.0,
    "rho": 1e-3,  # -30 dB
    "kappa1": 3.5,
    "kappa2": 2.8,
    "xi1": 1.0,
    "xi2": 4.4,
    "beta_ris": 10 ** 0.3,  # 3 dB
    "noise_w": 10 ** (-19.9),  # -169 dBm = 10^-16.9 mW
    "delta": 0.1,
    "horizon_s": 30.0,
    "a_max": 2.0,
}


@pytest.mark.parametrize("key,value", sorted(PAPER_VECTORS.items()))
def test_default_vectors_are_the_papers(sc, key, value):
    v = getattr(sc, key)
    assert isinstance(v, np.ndarray) and v.shape == (3,)
    np.testing.assert_array_equal(v, np.array(value))


@pytest.mark.parametrize("key,value", sorted(PAPER_SCALARS.items()))
def test_default_scalars_are_the_papers(sc, key, value):
    assert math.isclose(getattr(sc, key), value, rel_tol=1e-12, abs_tol=0.0), (key, getattr(sc, key), value)


def test_derived_units(sc):
    # sigma^2 = -169 dBm: 10^(-16.9) mW -> W
    assert math.isclose(sc.noise_w * 1e3, 10 ** (-16.9), rel_tol=1e-12)
    assert isinstance(sc.n_x, int) and isinstance(sc.n_y, int)
    assert sc.n_elements == sc.n_x * sc.n_y
    assert sc.n_steps == 300
    assert 0 < sc.pitch_max_rad <= math.pi / 2
    assert sc.p_bs_w > 0 and sc.p_jam_w > 0
    assert sc.zeta >= 0 and math.isfinite(sc.zeta)
    assert sc.ris is True


def test_all_documented_attribute_names_exist(sc):
    names = ("n_x n_y n_elements q_bs q_jammer q_ris q_start q_goal p_bs_w p_jam_w noise_w rho kappa1 kappa2 xi1 "
             "xi2 beta_ris v_min v_max a_max pitch_max_rad delta horizon_s zeta ris n_steps goal_radius_m").split()
    missing = [n for n in names if not hasattr(sc, n)]
    assert not missing


@pytest.mark.parametrize("n,shape", [(20, (5, 4)), (40, (5, 8)), (10, (5, 2))])
def test_N_alias_gives_5_by_N_over_5(n, shape):
    s = load_scenario({"N": n})
    assert (s.n_x, s.n_y) == shape and s.n_elements == n


# --- validation -------------------------------------------------------------------------------------------------

def _raises_naming(key, *args, **kw):
    with pytest.raises(RisjamError) as exc:
        load_scenario(*args, **kw)
    assert key in str(exc.value), str(exc.value)
    assert "\n" not in str(exc.value).strip()


@pytest.mark.parametrize("n", [0, -5, -20])
def test_nonpositive_N_rejected(n):
    _raises_naming("'N'", {"N": n})


@pytest.mark.parametrize("key", ["n_x", "n_y"])
@pytest.mark.parametrize("value", [0, -1])
def test_nonpositive_array_dims_rejected(key, value):
    _raises_naming(key, {key: value})


@pytest.mark.parametrize("vmin,vmax", [(40.0, 40.0), (50.0, 40.0), (2.0, 1.0)])
def test_vmin_ge_vmax_rejected(vmin, vmax):
    with pytest.raises(RisjamError) as exc:
        load_scenario({"v_min": vmin, "v_max": vmax, "v_start_speed": min(vmin, vmax)})
    msg = str(exc.value)
    assert "v_min" in msg or "v_max" in msg


@pytest.mark.parametrize("key,value", [("v_max", "fast"), ("kappa1", "abc"), ("delta", "0.1s"), ("n_x", "five"),
                                       ("q_goal", "[1, 2, x]"), ("rho_db", None), ("zeta", [1, 2])])
def test_non_numeric_rejected_naming_key(key, value):
    _raises_naming(key, {key: value})


@pytest.mark.parametrize("value", ["abc", "42.5"])
def test_non_numeric_N_names_N(value):
    _raises_naming("'N'", [f"N={value}"])


def test_unknown_key_rejected_naming_key():
    _raises_naming("no_such_key", {"no_such_key": 1})
    _raises_naming("vmax", ["vmax=3"])
    _raises_naming("bogus", bogus=2)


def test_wrong_vector_length_rejected():
    _raises_naming("q_goal", {"q_goal": [1.0, 2.0]})


def test_replace_validates():
    s = load_scenario()
    with pytest.raises(RisjamError):
        s.replace(v_min=100.0)
    s2 = s.replace(zeta=2.0, N=40)
    assert s2.zeta == 2.0 and s2.n_elements == 40 and s.zeta == 30.0 and s.n_elements == 20  # s is unchanged


# --- override paths agree ---------------------------------------------------------------------------------------

def test_overrides_dict_list_kwargs_agree():
    a = load_scenario({"N": 40, "zeta": 2.5, "v_max": 30, "q_goal": [90, 50, 40]})
    b = load_scenario(["N=40", "zeta=2.5", "v_max=30", "q_goal=[90, 50, 40]"])
    c = load_scenario(N=40, zeta=2.5, v_max=30, q_goal=[90, 50, 40])
    for s in (a, b, c):
        assert (s.n_x, s.n_y, s.n_elements) == (5, 8, 40)
        assert s.zeta == 2.5 and s.v_max == 30.0
        np.testing.assert_array_equal(s.q_goal, [90.0, 50.0, 40.0])
    assert a == b == c
    assert a.to_dict() == b.to_dict() == c.to_dict()
    assert a != load_scenario()


def test_string_values_are_parsed_to_numbers():
    s = load_scenario(["p_jam_dbm=20", "ris=false"])
    assert math.isclose(s.p_jam_w, 0.1, rel_tol=1e-12)
    assert s.ris is False


def test_toml_file_override(tmp_path):
    p = tmp_path / "alt.toml"
    p.write_text('n_y = 8\nzeta = 3.0\nq_ris = [40.0, 45.0, 20.0]\nrho_db = -20.0\n')
    s = load_scenario(path=p)
    assert (s.n_x, s.n_y, s.n_elements) == (5, 8, 40)
    assert s.zeta == 3.0
    np.testing.assert_array_equal(s.q_ris, [40.0, 45.0, 20.0])
    assert math.isclose(s.rho, 1e-2, rel_tol=1e-12)
    # untouched keys keep the paper values
    np.testing.assert_array_equal(s.q_goal, [100.0, 60.0, 50.0])
    assert s.kappa1 == 3.5
    # explicit overrides beat the file
    s2 = load_scenario({"zeta": 0.5}, path=p)
    assert s2.zeta == 0.5 and s2.n_y == 8


def test_toml_file_bad_key_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("zzz_unknown = 1\n")
    _raises_naming("zzz_unknown", path=p)
    _raises_naming("nope.toml", path=tmp_path / "nope.toml")


def test_test_protocol_slots():
    """Sec. V-C: every test episode has the trained T_w = 300 slots (δ = T/300); fixed_delta keeps δ = 0.1 s."""
    from risjam.scenario import scenario_for_test

    sc = load_scenario()
    for t in (5.0, 30.0, 40.0):
        paper = scenario_for_test(sc, t)
        assert paper.n_steps == 300 and math.isclose(paper.delta * 300, t) and paper.horizon_s == t
        fixed = scenario_for_test(sc.replace(test_slots="fixed_delta"), t)
        assert fixed.delta == 0.1 and fixed.n_steps == round(t / 0.1)


def test_recorded_scenario_without_new_keys_is_recreated_as_trained():
    """A config.json written before a key existed loads with the value that reproduces the old model."""
    from risjam.errors import RisjamError
    from risjam.scenario import LEGACY_VALUES, scenario_from_record

    record = {k: v for k, v in load_scenario().to_dict().items() if k not in LEGACY_VALUES}
    old = scenario_from_record(record)
    for k, v in LEGACY_VALUES.items():
        assert getattr(old, k) == v
    assert scenario_from_record(load_scenario(N=40).to_dict()) == load_scenario(N=40)
    with pytest.raises(RisjamError, match="lacks keys"):
        scenario_from_record({"n_x": 5})


@pytest.mark.parametrize("key,value", [("ris_fading", "sometimes"), ("aoa_sign", "up"), ("ju_rician", "x"),
                                       ("test_slots", "many"), ("phase_bits", "-1"), ("phase_bits", "1.5"),
                                       ("z_min_m", "nan")])
def test_new_keys_reject_bad_values(key, value):
    from risjam.errors import RisjamError

    with pytest.raises(RisjamError, match=key):
        load_scenario({key: value})
