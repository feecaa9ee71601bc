"""The typed, validated scenario: every number of the system model (Table I, Sec. V, and our documented defaults).

Fields carry the units of the shipped ``scenario.toml`` (dB, dBm, degrees); properties expose the SI / linear values
the simulator uses (``p_bs_w``, ``rho``, ``beta_ris``, ``pitch_max_rad`` ...).  ``load_scenario(overrides)`` is the
one way in: it reads the default file (or another TOML), applies overrides (``{"N": 40}``, ``{"p_jam_dbm": "20"}``,
``["zeta=2"]``) and validates, raising :class:`RisjamError` that names the offending key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from risjam.errors import RisjamError, did_you_mean

_VEC_KEYS = ("q_bs", "q_jammer", "q_ris", "q_start", "q_goal")


def _vec(value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Scenario:
    """All fields are required: their defaults live only in the shipped scenario.toml (see load_scenario)."""

    # geometry, m
    q_bs: np.ndarray
    q_jammer: np.ndarray
    q_ris: np.ndarray
    q_start: np.ndarray
    q_goal: np.ndarray
    # RIS
    n_x: int
    n_y: int
    spacing_wavelengths: float
    ris: bool
    ris_geometry: str
    aoa_sign: str
    phase_bits: int
    # channel
    rho_db: float
    kappa1: float
    kappa2: float
    xi1: float
    xi2: float
    beta_ris_db: float
    noise_dbm: float
    p_bs_dbm: float
    p_jam_dbm: float
    ju_rician: str
    ris_fading: str
    ris_min_distance_m: float
    bs_min_distance_m: float
    jammer_min_distance_m: float
    evm: float
    # jammer motion (test-time extension; "static" is the paper's fixed jammer)
    jammer_motion: str
    jammer_speed_mps: float
    jammer_memory: float
    jammer_patrol_radius_m: float
    # mobility
    v_min: float
    v_max: float
    a_max: float
    pitch_max_deg: float
    v_start_speed: float
    v_start_heading: str
    z_min_m: float
    envelope_rule: str
    # time and reward
    delta: float
    horizon_s: float
    test_slots: str
    zeta: float
    # randomness and reporting
    start_jitter_m: float
    goal_radius_m: float

    def __post_init__(self) -> None:
        for key in _VEC_KEYS:
            object.__setattr__(self, key, _vec(getattr(self, key)))
        _validate(self)

    # --- linear / SI views (the names the simulator and the acceptance checks read) ---
    @property
    def n_elements(self) -> int:
        """N = N_x N_y."""
        return self.n_x * self.n_y

    @property
    def p_bs_w(self) -> float:
        return 10 ** ((self.p_bs_dbm - 30.0) / 10.0)

    @property
    def p_jam_w(self) -> float:
        return 10 ** ((self.p_jam_dbm - 30.0) / 10.0)

    @property
    def noise_w(self) -> float:
        return 10 ** ((self.noise_dbm - 30.0) / 10.0)

    @property
    def rho(self) -> float:
        return 10 ** (self.rho_db / 10.0)

    @property
    def beta_ris(self) -> float:
        return 10 ** (self.beta_ris_db / 10.0)

    @property
    def pitch_max_rad(self) -> float:
        return math.radians(self.pitch_max_deg)

    @property
    def sinr_ceiling_db(self) -> float:
        """10 log10(1/(2κ²)): the SINR the EVM κ = ``evm`` allows as the signal grows (inf for ideal hardware)."""
        return 10 * math.log10(1.0 / (2.0 * self.evm**2)) if self.evm > 0 else math.inf

    @property
    def n_steps(self) -> int:
        """T_w = T / delta slots."""
        return int(round(self.horizon_s / self.delta))

    @property
    def v_start(self) -> np.ndarray:
        """V_0: speed ``v_start_speed`` towards q_F (or along +x)."""
        if self.v_start_heading == "goal":
            d = self.q_goal - self.q_start
            d = d / np.linalg.norm(d)
        else:
            d = np.array([1.0, 0.0, 0.0])
        return self.v_start_speed * d

    # --- conveniences ---
    def replace(self, **overrides: Any) -> "Scenario":
        """A validated copy with ``overrides`` (same keys and aliases as :func:`load_scenario`)."""
        data = self.to_dict()
        data.update(_normalise_overrides(overrides))
        return _from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict of the fields (TOML units)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Scenario) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(sorted(self.to_dict().items())))


_TYPE_NAMES = {"int": int, "float": float, "bool": bool, "str": str, "np.ndarray": np.ndarray}
FIELD_TYPES: dict[str, type] = {f.name: _TYPE_NAMES[str(f.type)] for f in fields(Scenario)}
ALIASES = ("N",)  # N=40 -> n_x=5, n_y=8 (the paper's 5 x N/5 arrays)


_CHOICES = {"ris_geometry": ("paper", "xz"), "aoa_sign": ("paper", "consistent"), "ju_rician": ("bs", "jammer"),
            "ris_fading": ("episode", "slot"), "test_slots": ("paper", "fixed_delta"),
            "jammer_motion": ("static", "gauss_markov", "patrol"), "envelope_rule": ("scale", "project")}


def _validate(s: Scenario) -> None:
    def bad(key: str, why: str) -> RisjamError:
        return RisjamError(f"scenario key {key!r}: {why} (got {getattr(s, key)!r})")

    for key in _VEC_KEYS:
        v = getattr(s, key)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise bad(key, "must be 3 finite numbers [x, y, z]")
    for key in ("n_x", "n_y"):
        if not isinstance(getattr(s, key), int) or getattr(s, key) <= 0:
            raise bad(key, "must be a positive integer")
    positive = ("spacing_wavelengths", "kappa1", "kappa2", "xi1", "v_max", "a_max", "delta", "horizon_s")
    for key in positive:
        if not getattr(s, key) > 0:
            raise bad(key, "must be > 0")
    finite = [f.name for f in fields(s) if FIELD_TYPES[f.name] is float]
    for key in finite:
        if not math.isfinite(getattr(s, key)):
            raise bad(key, "must be finite")
    if not 0 < s.v_min < s.v_max:
        raise RisjamError(f"scenario keys 'v_min'/'v_max': need 0 < v_min < v_max (got {s.v_min}, {s.v_max})")
    if not 0 < s.pitch_max_deg <= 90:
        raise bad("pitch_max_deg", "must be in (0, 90]")
    if not s.v_min <= s.v_start_speed <= s.v_max:
        raise bad("v_start_speed", f"must lie in [v_min, v_max] = [{s.v_min}, {s.v_max}] by (1e)")
    if s.v_start_heading not in ("goal", "x"):
        raise bad("v_start_heading", "must be 'goal' or 'x'")
    for key, choices in _CHOICES.items():
        if getattr(s, key) not in choices:
            raise bad(key, "must be " + " or ".join(repr(c) for c in choices))
    if not 0 <= s.phase_bits <= 16:
        raise bad("phase_bits", "must be 0 (continuous) or 1..16 bits")
    for key in ("ris_min_distance_m", "bs_min_distance_m", "jammer_min_distance_m"):
        if not getattr(s, key) >= 0:
            raise bad(key, "must be >= 0 (0: no bound, the paper)")
    if not 0 <= s.evm < 1:
        raise bad("evm", "must be in [0, 1) (an EVM of 0.08 is 8 %; 0: ideal hardware, the paper)")
    if s.jammer_speed_mps < 0:
        raise bad("jammer_speed_mps", "must be >= 0")
    if not 0 <= s.jammer_memory <= 1:
        raise bad("jammer_memory", "must be in [0, 1]")
    if not s.jammer_patrol_radius_m > 0:
        raise bad("jammer_patrol_radius_m", "must be > 0")
    if s.zeta < 0 or s.start_jitter_m < 0 or s.goal_radius_m < 0:
        key = "zeta" if s.zeta < 0 else "start_jitter_m" if s.start_jitter_m < 0 else "goal_radius_m"
        raise bad(key, "must be >= 0")
    if abs(s.horizon_s / s.delta - round(s.horizon_s / s.delta)) > 1e-9 * max(1.0, s.horizon_s / s.delta):
        raise RisjamError(f"scenario keys 'horizon_s'/'delta': T/delta must be a whole number of slots "
                          f"(got {s.horizon_s}/{s.delta})")
    v0 = s.v_start
    if abs(v0[2]) > math.sin(s.pitch_max_rad) * np.linalg.norm(v0) + 1e-12:
        raise bad("v_start_heading", "the initial velocity violates the pitch limit (1f)")
    for key in ("q_start", "q_goal"):
        if getattr(s, key)[2] - (s.start_jitter_m if key == "q_start" else 0.0) < s.z_min_m:
            raise bad(key, f"lies below the altitude floor z_min_m = {s.z_min_m} (with start_jitter_m)")
    if np.array_equal(s.q_ris, s.q_bs) or np.array_equal(s.q_ris, s.q_jammer):
        raise bad("q_ris", "must differ from q_bs and q_jammer (d_BR, d_JR > 0)")


def _parse_value(key: str, value: Any) -> Any:
    kind = FIELD_TYPES[key]
    try:
        if kind is np.ndarray:
            if isinstance(value, str):
                value = [float(x) for x in value.strip("[] ").split(",")]
            return _vec(value)
        if kind is bool:
            if isinstance(value, str):
                low = value.strip().lower()
                if low not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(value)
                return low in ("true", "1", "yes")
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(value)
            return bool(value)
        if kind is int:
            if isinstance(value, bool):
                raise ValueError(value)
            f = float(value)
            if f != int(f):
                raise ValueError(value)
            return int(f)
        if kind is float:
            if isinstance(value, bool):
                raise ValueError(value)
            return float(value)
        return str(value)
    except (TypeError, ValueError):
        name = "a list of 3 numbers" if kind is np.ndarray else kind.__name__
        raise RisjamError(f"scenario key {key!r}: expected {name}, got {value!r}") from None


def _normalise_overrides(overrides: Mapping[str, Any] | Iterable[str] | None) -> dict[str, Any]:
    """Accept a mapping or ``key=value`` strings; expand aliases; parse and type-check each value."""
    if overrides is None:
        return {}
    if not isinstance(overrides, Mapping):
        pairs: dict[str, Any] = {}
        for item in overrides:
            if "=" not in item:
                raise RisjamError(f"override {item!r} is not of the form key=value")
            k, v = item.split("=", 1)
            pairs[k.strip()] = v.strip()
        overrides = pairs
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        if key == "N":
            try:
                n = int(float(value))
                if isinstance(value, bool) or n != float(value):
                    raise ValueError(value)
            except (TypeError, ValueError):
                n = 0
            if n <= 0 or n % 5:
                raise RisjamError(f"scenario key 'N': expected a positive multiple of 5 (5 x N/5 URA), got {value!r}; "
                                  "set n_x and n_y for other shapes")
            out["n_x"], out["n_y"] = 5, n // 5
            continue
        if key not in FIELD_TYPES:
            raise RisjamError(f"unknown scenario key {key!r}{did_you_mean(key, [*FIELD_TYPES, 'N'])}; "
                              f"known keys: {', '.join(sorted(FIELD_TYPES))}, N")
        out[key] = _parse_value(key, value)
    return out


def _from_dict(data: Mapping[str, Any]) -> Scenario:
    return Scenario(**{k: _parse_value(k, v) for k, v in data.items()})


def default_scenario_path() -> Path:
    return Path(str(resources.files("risjam") / "scenario.toml"))


#: the shipped named scenarios (``risjam/presets/<name>.toml``), loadable by name wherever a scenario file is accepted
#: (``--scenario validated``, ``load_scenario(path="validated")``): "paper" is the shipped defaults themselves
PRESETS = ("paper", "bounded", "validated")


def preset_path(name: str) -> Path:
    """The file of the shipped named scenario ``name`` (one of :data:`PRESETS`)."""
    if name not in PRESETS:
        raise RisjamError(f"unknown scenario preset {name!r}{did_you_mean(name, PRESETS)}; "
                          f"presets: {', '.join(PRESETS)}")
    return Path(str(resources.files("risjam") / "presets" / f"{name}.toml"))


def preset_overrides(name: str) -> dict[str, Any]:
    """The scenario keys a shipped preset sets (its file's keys, normalised as ``--scenario`` reads them)."""
    return _read_toml(preset_path(name))


def scenario_path(path: str | Path) -> Path:
    """A scenario file given as a path or as the name of a shipped preset: a bare name (no directory, no suffix) that
    is a preset and not an existing file is the preset; anything else is a path (a missing file is an error when
    read, naming the presets when it looks like a misspelt one)."""
    p = Path(path)
    if p.parent == Path(".") and not p.suffix and not p.exists():
        if str(p) in PRESETS:
            return preset_path(str(p))
        raise RisjamError(f"scenario file not found: {p} (not a shipped preset either{did_you_mean(str(p), PRESETS)}; "
                          f"presets: {', '.join(PRESETS)})")
    return p


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return _normalise_overrides(tomllib.loads(path.read_text()))
    except FileNotFoundError:
        raise RisjamError(f"scenario file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise RisjamError(f"scenario file {path} is not valid TOML: {exc}") from None


def load_scenario(overrides: Mapping[str, Any] | Iterable[str] | None = None, path: str | Path | None = None,
                  **kw: Any) -> Scenario:
    """The shipped defaults, then the keys of ``path`` (a partial TOML is fine, or the name of a shipped preset,
    :data:`PRESETS`: ``path="validated"``), then overrides; validated.

    ``load_scenario({"N": 40})``, ``load_scenario(["N=40"])`` and ``load_scenario(N=40)`` are equivalent.
    """
    data = _read_toml(default_scenario_path())
    if path is not None:
        data.update(_read_toml(scenario_path(path)))
    data.update(_normalise_overrides(overrides))
    data.update(_normalise_overrides(kw))
    return _from_dict(data)


#: Keys added after the first release, with the value that reproduces the model before they existed (no floor,
#: B-R/J-R redrawn every slot, δ kept in tests, a static jammer, ...): a run recorded without them is re-created as it
#: was trained.  The jammer-motion parameters are no-ops while ``jammer_motion = "static"`` (they take the defaults).
LEGACY_VALUES: dict[str, Any] = {"z_min_m": -1e9, "ris_fading": "slot", "aoa_sign": "paper", "ju_rician": "bs",
                                 "test_slots": "fixed_delta", "phase_bits": 0, "jammer_motion": "static",
                                 "jammer_speed_mps": 5.0, "jammer_memory": 0.7, "jammer_patrol_radius_m": 20.0,
                                 "ris_min_distance_m": 0.0, "evm": 0.0,
                                 "bs_min_distance_m": 0.0, "jammer_min_distance_m": 0.0, "envelope_rule": "scale"}


def scenario_from_record(record: Mapping[str, Any]) -> Scenario:
    """The scenario a run's ``config.json`` recorded; keys it predates take their :data:`LEGACY_VALUES`."""
    data = {k: v for k, v in LEGACY_VALUES.items() if k not in record}
    data.update(record)
    missing = sorted(set(FIELD_TYPES) - set(data))
    if missing:
        more = f" and {len(missing) - 4} more" if len(missing) > 4 else ""
        raise RisjamError(f"the recorded scenario lacks keys {missing[:4]}{more}")
    return _from_dict(data)


def scenario_for_test(trained: Scenario, duration_s: float) -> Scenario:
    """The scenario of a test episode of duration T (Sec. V-C): the trained slot count with δ = T / T_w
    (``test_slots = "paper"``), or the trained δ with T / δ slots (``"fixed_delta"``)."""
    if trained.test_slots == "paper":
        return trained.replace(horizon_s=float(duration_s), delta=float(duration_s) / trained.n_steps)
    return trained.replace(horizon_s=float(duration_s))


def as_table(scenario: Scenario) -> list[tuple[str, str]]:
    """(key, value) rows of the resolved scenario plus its derived linear values, for ``risjam scenario show``."""
    rows = [(k, str(v)) for k, v in scenario.to_dict().items()]
    derived = ("n_elements", "n_steps", "p_bs_w", "p_jam_w", "noise_w", "rho", "beta_ris", "pitch_max_rad",
               "sinr_ceiling_db")
    rows += [(f"{k} (derived)", f"{getattr(scenario, k):.6g}") for k in derived]
    return rows


__all__ = ["Scenario", "load_scenario", "default_scenario_path", "PRESETS", "preset_path", "scenario_path", "as_table", "scenario_from_record", "scenario_for_test"]
