"""Columns and dtypes of every tidy (long-format) table risjam writes.

One place for the writers, the readers and the tests.  Each table is a mapping column -> dtype, in column order, plus
the key columns that identify one row uniquely.  Readers validate with :func:`read_table`, which raises a one-line
:class:`RisjamError` for a missing file, a missing column, a wrong dtype, NaN or a duplicated key.

The test tables carry ``nominal``: True on rows flown against the scenario's (trained) jammer position, False on the
robustness rows of other positions (Fig 11), so that a groupby over ``df[df.nominal]`` compares like with like.
Files written before the column existed still load: :func:`read_table` derives it from ``jammer_x``/``jammer_y`` and
the scenario's jammer, found in ``landmarks.csv`` beside the file (a gathered results directory) or in the run's
``config.json`` one level up (``<run>/test*/episodes.csv``).

The ``algo`` column names the *system* (:func:`system_name`): the algorithm (td3, ddpg, baseline1, baseline2,
baseline3, the references), with ``-b<b>`` appended for a system trained (or run) with b-bit RIS phases (scenario key
``phase_bits`` = b > 0), e.g. ``td3-b1`` for reproduce-all's ``td3-N20-b1``; so a system trained with quantised
phases has its own rows beside the continuous one, and ``(algo, n_elements)`` stays the system key of every table.
The beyond-the-paper tables use the same names (``beyond_phase_bits`` also keeps ``trained_phase_bits``).
"""

from __future__ import annotations

import gzip
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from risjam.storage.atomic import atomic_write_bytes
from risjam.errors import RisjamError


def system_name(algo: str, phase_bits: int = 0) -> str:
    """The ``algo`` column value of a system: ``algo``, or ``<algo>-b<phase_bits>`` when run with b-bit phases."""
    return f"{algo}-b{int(phase_bits)}" if int(phase_bits) > 0 else str(algo)


@dataclass(frozen=True)
class Table:
    name: str
    columns: dict[str, str]  # column -> pandas dtype ("int64", "float64", "string")
    key: tuple[str, ...]
    doc: str
    #: float columns added after files of the table were committed: a file without one still reads (the column is
    #: filled with NaN, "not recorded"), and NaN is allowed in them; writers of this version always fill them
    optional: tuple[str, ...] = ()

    def empty(self) -> pd.DataFrame:
        """A frame of this table with no rows (its columns and dtypes), e.g. a results directory without training."""
        return pd.DataFrame({c: pd.Series(dtype=d) for c, d in self.columns.items()})


TRAIN = Table(
    "train",
    {
        "algo": "string",  # the system (system_name): td3 | ddpg | baseline1 | baseline2 | td3-b1 (1-bit phases)
        "n_elements": "int64",  # RIS elements N (0 for Baseline 1: no RIS)
        "seed": "int64",
        "episode": "int64",  # 1-based training episode
        "episode_reward": "float64",  # sum over the episode of r_t, eq. (eq-reward)
        "mean_rate": "float64",  # mean of R_U^t over the episode, bit/s/Hz
        "final_distance": "float64",  # ‖q_T − q_F‖ at the end of the episode, m
        "steps": "int64",  # slots in the episode
        # collapse diagnostics, optional (NaN when read from a file written before them, e.g. the committed results);
        # saturation counts |mu| >= 0.99, i.e. pre-tanh |x| >= 2.65, of the noise-free actor output, in warm-up too
        "saturation": "float64",  # fraction of the episode's (slot, action component) with abs(mu(s)) >= 0.99, in [0, 1]
        "accel_saturation": "float64",  # the same over the 3 acceleration components only (the collapse rule's column)
        "closest_ris_m": "float64",  # closest approach to the RIS: min over slots t = 1..T_w of ‖q_t − q_R‖, m
    },
    ("algo", "n_elements", "seed", "episode"),
    "One row per (system, seed, training episode).",
    optional=("saturation", "accel_saturation", "closest_ris_m"),
)

TEST_EPISODES = Table(
    "test_episodes",
    {
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",  # training seed of the policy
        "duration_s": "float64",  # mission duration T
        "jammer_x": "float64",  # jammer position of the test, m
        "jammer_y": "float64",
        "nominal": "bool",  # True iff (jammer_x, jammer_y) is the scenario's (trained) jammer position
        "episode": "int64",  # 0-based test episode index (fading key (TEST_STREAM, episode), the same for every system)
        "mean_rate": "float64",  # (1/T_w) sum_t R_U^t, bit/s/Hz
        "sum_rate": "float64",  # sum_t R_U^t
        "final_distance": "float64",  # ‖q_{T_w} − q_F‖, m
        "reached": "int64",  # 1 if final_distance <= the scenario's goal radius
    },
    ("algo", "n_elements", "seed", "duration_s", "jammer_x", "jammer_y", "episode"),
    "One row per (system, seed, mission duration, jammer position, noise-free test episode).",
)

TEST_STEPS = Table(
    "test_steps",
    {
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",
        "duration_s": "float64",
        "jammer_x": "float64",
        "jammer_y": "float64",
        "nominal": "bool",  # True iff (jammer_x, jammer_y) is the scenario's (trained) jammer position
        "episode": "int64",  # 0-based test episode index, as in test_episodes
        "t": "float64",  # time after the slot, s (slot index * delta)
        "x": "float64",
        "y": "float64",
        "z": "float64",
        "rate": "float64",  # R_U^t of this slot
        "distance_to_goal": "float64",
    },
    ("algo", "n_elements", "seed", "duration_s", "jammer_x", "jammer_y", "episode", "t"),
    "Per-slot trajectory of the first few test episodes (the 'trajectory subset').",
)

LANDMARKS = Table(
    "landmarks",
    {"name": "string", "x": "float64", "y": "float64", "z": "float64"},
    ("name",),
    "Scenario points for the trajectory plots: start, goal, bs, jammer, ris; ground carries the floor z_min in z.",
)

SWEEP_METRICS: dict[str, str] = {
    "point": "string",  # the point's run-directory name, key=value,... ("default": every key at its default)
    "varied": "string",  # the --vary key this point varies ("none" for the default point and pure --grid points)
    "algo": "string",
    "n_elements": "int64",
    "seed": "int64",  # training seed (one ensemble member)
    "duration_s": "float64",  # test mission duration T
    "episodes": "int64",  # test episodes behind the row
    "mean_rate": "float64",  # mean over the test episodes of (1/T_w) sum_t R_U^t, bit/s/Hz
    "final_distance": "float64",  # median over the test episodes of ||q_{T_w} - q_F||, m (the ζ calibration statistic)
    "mean_final_distance": "float64",  # mean of the same, m
    "reached": "float64",  # fraction of test episodes ending within the goal radius
    "train_episodes": "int64",  # training episodes per seed
    "goal_radius_m": "float64",  # the scenario's goal radius (eq. 1b is met when final_distance <= it)
}


def sweep_table(keys: tuple[str, ...] | list[str]) -> Table:
    """The ``sweep.csv`` of a sweep over ``keys``: one text column per swept key (the value the point used, as given
    on the command line or recorded in config.json), then :data:`SWEEP_METRICS`; one row per (point, system, seed, T)."""
    clash = [k for k in keys if k in SWEEP_METRICS]
    if clash:
        raise RisjamError(f"sweep keys {clash} collide with sweep.csv's metric columns")
    return Table("sweep", {**{k: "string" for k in keys}, **SWEEP_METRICS},
                 ("point", "algo", "n_elements", "seed", "duration_s"),
                 "One row per (sweep point, system, training seed, test duration).")


def read_sweep(path: str | os.PathLike) -> pd.DataFrame:
    """Read and validate a ``sweep.csv``; its swept keys are the columns before ``point``."""
    found = table_file(path)
    if found is None:
        raise RisjamError(f"missing sweep CSV: {Path(path)}")
    path = found
    try:
        header = list(pd.read_csv(path, nrows=0).columns)
    except Exception as exc:  # pandas raises many types for corrupt files
        raise RisjamError(f"corrupt CSV {path}: {exc}") from None
    if "point" not in header:
        raise RisjamError(f"{path}: not a sweep table (no 'point' column)")
    return read_table(path, sweep_table(header[: header.index("point")]))


TABLES = {t.name: t for t in (TRAIN, TEST_EPISODES, TEST_STEPS, LANDMARKS)}


def _as_bool(col: pd.Series, name: str) -> pd.Series:
    """A boolean column from bools, 0/1 or the text True/False (``astype(bool)`` would call any text True)."""
    if col.dtype == bool:
        return col
    text = col.astype(str).str.strip().str.lower().map({"true": True, "false": False, "1": True, "0": False,
                                                         "1.0": True, "0.0": False})
    if text.isna().any():
        bad = col[text.isna()].iloc[0]
        raise ValueError(f"column {name!r} holds {bad!r}, not True/False")
    return text.astype(bool)


def coerce(df: pd.DataFrame, table: Table) -> pd.DataFrame:
    """Return ``df`` with exactly the table's columns, in order, cast to their dtypes."""
    missing = [c for c in table.columns if c not in df.columns and c not in table.optional]
    if missing:
        raise RisjamError(f"{table.name} table lacks columns {missing}")
    absent = [c for c in table.optional if c not in df.columns]
    out = (df.assign(**{c: np.nan for c in absent}) if absent else df)[list(table.columns)].reset_index(drop=True)
    for c in (c for c, d in table.columns.items() if d == "bool"):
        out[c] = _as_bool(out[c], c)
    return out.astype(table.columns)


def with_nominal(df: pd.DataFrame, jammer: tuple[float, float]) -> pd.DataFrame:
    """``df`` (a test table) with ``nominal`` set from its jammer columns: True where they equal ``jammer`` (x, y)."""
    out = df.copy()
    out["nominal"] = (np.isclose(out["jammer_x"].to_numpy(float), float(jammer[0]), rtol=0, atol=1e-6)
                      & np.isclose(out["jammer_y"].to_numpy(float), float(jammer[1]), rtol=0, atol=1e-6))
    return out


def recorded_jammer(path: str | os.PathLike) -> tuple[float, float] | None:
    """The scenario's jammer (x, y) for a test table at ``path``: from ``landmarks.csv`` beside it, else from the
    run's ``config.json`` one directory up; None if neither exists."""
    path = Path(path)
    marks = path.parent / "landmarks.csv"
    if has_table(marks):
        lm = read_table(marks, LANDMARKS)
        row = lm[lm["name"] == "jammer"]
        if len(row):
            return float(row["x"].iloc[0]), float(row["y"].iloc[0])
    config = path.parent.parent / "config.json"
    if config.is_file():
        try:
            q = json.loads(config.read_text())["scenario"]["q_jammer"]
            return float(q[0]), float(q[1])
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            raise RisjamError(f"corrupt run config {config}: {exc}") from None
    return None


def validate(df: pd.DataFrame, table: Table, where: str = "") -> pd.DataFrame:
    """Check columns, dtypes, NaN and key uniqueness; return the coerced frame."""
    where = where or table.name
    try:
        out = coerce(df, table)
    except (ValueError, TypeError) as exc:
        raise RisjamError(f"{where}: a column has the wrong type ({exc})") from None
    except RisjamError as exc:
        raise RisjamError(f"{where}: {exc}") from None
    nan_cols = [c for c in out.columns if c not in table.optional and out[c].isna().any()]
    if nan_cols:
        raise RisjamError(f"{where}: NaN in columns {nan_cols}")
    if out.duplicated(list(table.key)).any():
        raise RisjamError(f"{where}: duplicated rows for key {list(table.key)}")
    return out


#: a table whose CSV text is larger than this (bytes) is written gzip-compressed, as ``<name>.csv.gz``: the large
#: test and training tables of a paper-size run (a repository's size limits), never the small ones of a smoke run
COMPRESS_ABOVE = 32 * 1024
GZ = ".gz"


def plain_path(path: str | os.PathLike) -> Path:
    """``X.csv`` for ``X.csv`` or ``X.csv.gz``: the name a table is asked for by."""
    path = Path(path)
    return path.with_name(path.name[: -len(GZ)]) if path.name.endswith(GZ) else path


def table_file(path: str | os.PathLike) -> Path | None:
    """The file holding the table ``path`` names (``X.csv`` or ``X.csv.gz``, asked for by either name): the
    compressed one if it exists, else the plain one; None if neither exists."""
    plain = plain_path(path)
    packed = plain.with_name(plain.name + GZ)
    return next((p for p in (packed, plain) if p.is_file()), None)


def has_table(path: str | os.PathLike) -> bool:
    """Whether the table ``path`` names exists as ``X.csv`` or ``X.csv.gz``."""
    return table_file(path) is not None


def csv_bytes(text: str, compress: bool) -> bytes:
    """The bytes of a CSV file: ``text``, or gzip of it with no file name and mtime 0 in the header, so the same
    numbers always give the same bytes (RFC 1952 header: no FNAME, MTIME = 0)."""
    data = text.encode()
    return gzip.compress(data, compresslevel=6, mtime=0) if compress else data


def read_table(path: str | os.PathLike, table: Table, jammer: tuple[float, float] | None = None) -> pd.DataFrame:
    """Read and validate one CSV (``X.csv`` or ``X.csv.gz``, asked for by either name); a missing or corrupt file
    raises :class:`RisjamError`.

    A test table written before the ``nominal`` column existed gets it derived from ``jammer`` (x, y) or, by default,
    from :func:`recorded_jammer`.
    """
    found = table_file(path)
    if found is None:
        raise RisjamError(f"missing {table.name} CSV: {Path(path)}")
    path = found
    try:
        df = pd.read_csv(path)
    except Exception as exc:  # pandas raises many types for corrupt files
        raise RisjamError(f"corrupt CSV {path}: {exc}") from None
    if "nominal" in table.columns and "nominal" not in df.columns and {"jammer_x", "jammer_y"} <= set(df.columns):
        jammer = jammer if jammer is not None else recorded_jammer(path)
        if jammer is None:
            raise RisjamError(f"{path}: no 'nominal' column, and no landmarks.csv beside it or run config.json above "
                              "it to derive it from")
        df = with_nominal(df, jammer)
    for col, dtype in table.columns.items():  # an empty cell of a text column is the empty text (CSV has no NaN text)
        if dtype == "string" and col in df.columns and col not in table.optional:
            df[col] = df[col].where(df[col].notna(), "")
    return validate(df, table, where=str(path))


def read_optional(path: str | os.PathLike, table: Table) -> pd.DataFrame | None:
    """:func:`read_table`, or None when the table is absent (an experiment not run); a corrupt one still raises."""
    return read_table(path, table) if has_table(path) else None


def write_table(df: pd.DataFrame, path: str | os.PathLike, table: Table, compress: bool | None = None) -> Path:
    """Validate and write atomically (temp file in the same directory, then ``os.replace``); return the file written.

    ``path`` names ``X.csv``; the file is ``X.csv.gz`` (:func:`csv_bytes`) when ``compress``, by default when the CSV
    text exceeds :data:`COMPRESS_ABOVE`.  The other form of the table, if present, is removed after the write, so
    a reader finds the new table whole and only it.
    """
    plain = plain_path(path)
    out = validate(df, table, where=str(plain))
    unrecorded = [c for c in table.optional if out[c].isna().all()]  # a table of old files stays as it was written
    text = (out.drop(columns=unrecorded) if unrecorded else out).to_csv(index=False, float_format="%.10g")
    compress = len(text) > COMPRESS_ABOVE if compress is None else compress
    target, other = (plain.with_name(plain.name + GZ), plain) if compress else (plain, plain.with_name(plain.name + GZ))
    atomic_write_bytes(target, csv_bytes(text, compress))
    if other.is_file():
        other.unlink()
    return target


# --- beyond the paper (risjam.protocol.beyond, Figs 12-15): test-time experiments, one row per test episode ---
# (no sum_rate: every mission has T_w = 300 slots, so it is 300 x mean_rate; files written with it still read, the
# column dropped: it is left out to keep results/ within its size budget)
_BEYOND_OUTCOME = {
    "episode": "int64",  # 0-based test episode (fading key (TEST_STREAM, episode), as in test_episodes)
    "mean_rate": "float64",  # (1/T_w) sum_t R_U^t, bit/s/Hz
    "final_distance": "float64",  # ||q_{T_w} - q_F||, m
    "reached": "int64",  # 1 if final_distance <= the scenario's goal radius
}

BEYOND_CSI = Table(
    "beyond_csi",
    {
        "algo": "string",  # baseline2 (its flight policy with the imperfect-CSI phase solver)
        "n_elements": "int64",
        "seed": "int64",
        "duration_s": "float64",
        "impairment": "string",  # nmse_db (estimation error, fresh CSI) | delay_slots (exact CSI k slots old)
        "level": "float64",  # NMSE eps^2 in dB, or the delay k in slots
        **_BEYOND_OUTCOME,
    },
    ("algo", "n_elements", "seed", "duration_s", "impairment", "level", "episode"),
    "Fig 12: Baseline 2 under imperfect (NMSE) or outdated (delay) CSI; one row per (impairment level, seed, episode).",
)

BEYOND_PHASE_BITS = Table(
    "beyond_phase_bits",
    {
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",
        "trained_phase_bits": "int64",  # phase_bits the policy was trained with (0 = continuous)
        "phase_bits": "int64",  # phase_bits of the test (0 = continuous)
        "duration_s": "float64",
        **_BEYOND_OUTCOME,
    },
    ("algo", "n_elements", "seed", "trained_phase_bits", "phase_bits", "duration_s", "episode"),
    "Fig 13: every RIS system tested with b-bit phase shifters; one row per (system, seed, b, episode).",
)

BEYOND_JAMMER_MOTION = Table(
    "beyond_jammer_motion",
    {
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",
        "duration_s": "float64",
        "jammer_motion": "string",  # static | gauss_markov | patrol (scenario key of the test)
        "jammer_speed_mps": "float64",  # the test's motion parameters (unused by static)
        "jammer_memory": "float64",
        "jammer_patrol_radius_m": "float64",
        **_BEYOND_OUTCOME,
    },
    ("algo", "n_elements", "seed", "duration_s", "jammer_motion", "jammer_speed_mps", "jammer_memory",
     "jammer_patrol_radius_m", "episode"),
    "Fig 14: every system tested against a moving jammer; one row per (system, seed, motion model, episode).",
)

BEYOND_RIS_SIZE = Table(
    "beyond_ris_size",
    {
        "algo": "string",  # straight | straight-cophase | straight-dinkelbach | baseline2 (replayed flight)
        "n_elements": "int64",  # N = n_x * n_y of the test
        "n_x": "int64",
        "n_y": "int64",
        "flight": "string",  # whose flight: "straight", or "baseline2-N<n>" (Baseline 2's trained flight, replayed)
        "seed": "int64",
        "duration_s": "float64",
        **_BEYOND_OUTCOME,
    },
    ("algo", "n_x", "n_y", "flight", "seed", "duration_s", "episode"),
    "Fig 15: phase settings along a fixed flight for RIS sizes N = n_x n_y; one row per (system, N, seed, episode).",
)

BEYOND_VALIDITY = Table(
    "beyond_validity",
    {
        "algo": "string",
        "n_elements": "int64",
        "plan": "string",  # committed (the system as committed: policy, reference flight, plan) | replanned (Baseline 3
        # planned under the bounded model of the row)
        "model": "string",  # distance | evm | noise (one bound alone) | all (the three together); the paper's model
        # is test_episodes (same episodes)
        "ris_min_distance_m": "float64",  # the scenario keys of the row's model
        "evm": "float64",
        "noise_dbm": "float64",
        "seed": "int64",
        "duration_s": "float64",
        **_BEYOND_OUTCOME,
    },
    ("algo", "n_elements", "plan", "model", "seed", "duration_s", "episode"),
    "Fig 16: every system re-tested under each physical bound and all of them; one row per (system, plan, model, "
    "seed, T, episode).",
)

BEYOND_TABLES = {t.name: t for t in (BEYOND_CSI, BEYOND_PHASE_BITS, BEYOND_JAMMER_MOTION, BEYOND_RIS_SIZE,
                                     BEYOND_VALIDITY)}

#: the columns of a verdict by the calibrated rule (risjam.stats.statistics.decide), shared by claims and compare
VERDICT_COLUMNS = {
    "ci_lo": "float64",  # 95 % Welch t CI of diff over per-seed means (decides); -inf/inf if a learned side has one
    # seed; with no learned side, the episode bootstrap's CI
    "ci_hi": "float64",
    "p_value": "float64",  # Welch's two-sided p (NaN without two learned seeds on every learned side)
    "df": "float64",  # Welch-Satterthwaite degrees of freedom
    "p_perm": "float64",  # exact permutation p over seeds (sign flips or two-sample splits; NaN for 4-system contrasts)
    "seeds_needed": "float64",  # seeds per system for 80 % power at the observed effect (Welch); inf: >10000
    "boot_lo": "float64",  # 95 % two-stage bootstrap CI (seeds, then paired episodes): a description, not the rule
    "boot_hi": "float64",
}
#: NaN where undefined: p and df without two learned seeds on every learned side, p_perm for a 4-system contrast,
#: seeds_needed at a zero effect
VERDICT_NAN = ("p_value", "df", "p_perm", "seeds_needed")

# --- verdict tables of risjam.stats.report (claims.csv, goal_reach.csv, convergence.csv) ---
CLAIMS = Table(
    "claims",
    {
        "claim_id": "string",
        "group": "string",  # paper (a claim of Sec. V) | reference (a learned system vs the co-phased straight flight)
        "figure": "string",  # where the paper makes the claim
        "statement": "string",  # the paper's words, shortened
        "metric": "string",  # mean_rate | final_distance | reached | final_level | conv95_episode
        "duration": "string",  # "T=30 s", "mean over T=5-40 s", "slope over T=5-40 s" or "training"
        "system_a": "string",  # side A: a system or a contrast ("td3 N=40 - ddpg N=40")
        "system_b": "string",  # side B ("0" for a slope)
        "paper_direction": "string",  # ">" : the paper says A > B; "<" : A < B
        "seeds_a": "int64",  # training seeds behind side A (the smallest over its systems)
        "seeds_b": "int64",
        "mean_a": "float64",  # side A: weighted sum of the systems' means over seeds of their per-seed scores
        "mean_b": "float64",
        "diff": "float64",  # mean_a - mean_b
        **VERDICT_COLUMNS,
        "iqm_a": "float64",  # the same with interquartile means over seeds
        "iqm_b": "float64",
        "iqm_diff": "float64",
        "p_improve": "float64",  # P(a seed of A beats a seed of B in the paper's direction), ties 1/2
        "verdict": "string",  # Reproduced | Contradicted | Inconclusive (reference: Better | Worse | Inconclusive):
        # the calibrated rule, Welch's CI (ci_lo, ci_hi) excludes 0
        "verdict_bootstrap": "string",  # the same words from the earlier rule, the bootstrap CI (boot_lo, boot_hi)
        "diff_first_seeds": "float64",  # diff, p_value, verdict on each system's first run alone (its first seeds,
        "p_first_seeds": "float64",  # 0-4 in results/): what the seeds that runs added by `results add-seeds`
        "verdict_first_seeds": "string",  # changed; equal to diff, p_value, verdict where no run adds seeds
    },
    ("claim_id",),
    "One row per pairwise claim: difference over training seeds, Welch CI and p, permutation p, power, bootstrap CI, "
    "P(improvement), verdict (and the bootstrap rule's).",
    optional=(*VERDICT_NAN, "diff_first_seeds", "p_first_seeds", "verdict_first_seeds"),  # NaN: written before them
)

CALIBRATION = Table(
    "calibration",
    {
        "null": "string",  # the system and metric the null is fitted to, e.g. "baseline2 N=20 mean_rate"
        "kind": "string",  # two-sample | collapsed (a mixture with collapsed seeds) | one-sample (vs a constant)
        "seeds": "int64",  # seeds per system in the simulated comparison
        "rule": "string",  # welch (the calibrated rule that decides) | bootstrap (the earlier two-stage bootstrap)
        "trials": "int64",  # A/A trials
        "false_positive_rate": "float64",  # fraction of trials whose 95 % interval excludes 0 (nominal 0.05)
        "mc_se": "float64",  # its Monte-Carlo standard error
        "fit_mean": "float64",  # the fitted parameters (risjam.stats.calibration.Null)
        "fit_sd_seed": "float64",
        "fit_sd_shared": "float64",
        "fit_sd_noise": "float64",
        "fit_episodes": "int64",
        "fit_collapse_p": "float64",
        "fit_collapse_mean": "float64",
        "fit_collapse_sd": "float64",
    },
    ("null", "seeds", "rule"),
    "The verdict rule's false-positive rate on A/A nulls fitted to the test episodes (risjam.stats.calibration).",
)

COLLAPSE = Table(
    "collapse",
    {
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",
        "duration_s": "float64",  # the mission duration T of the flights read
        "episodes": "int64",  # trajectory episodes read (test/steps.csv)
        "frozen_share": "float64",  # fraction of slots whose applied acceleration is < 1e-3 m/s^2 on every axis
        "collapsed": "bool",  # frozen_share >= 0.5: the policy's output no longer moves the UAV
        "identical_to": "string",  # the other learned (system, seed) flying the same flight to 1e-3 m ("" if none)
    },
    ("algo", "n_elements", "seed"),
    "The test-time collapse rule (risjam.stats.measures.frozen_flights): one row per learned system and seed.",
)

COLLAPSE_DIAGNOSIS = Table(
    "collapse_diagnosis",
    {
        "run": "string",  # the run directory, relative to the results (or sweep) directory diagnosed
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",
        "duration_s": "float64",  # the mission flown (the training mission, T = 30 s)
        "envelope_rule": "string",  # the run's mobility rule for requests that break (1e)-(1f): scale | project
        "accel_saturation": "float64",  # share of (slot, acceleration component) with |mu| >= 0.99
        "phase_saturation": "float64",  # the same over the phase components (NaN-free; 0 without phases)
        "dead_share": "float64",  # share of slots whose non-zero request is applied as zero acceleration
        "lock": "string",  # the bound held at most dead slots: v_min | v_max | pitch | floor | none
        "live_noise": "float64",  # share of exploration draws that move the UAV, under the run's own rule
        "live_noise_project": "float64",  # the same draws under envelope_rule = "project"
        "noise_kept": "float64",  # share of the exploration noise (L1) the [-1, 1] clip leaves
        "mean_speed": "float64",  # m/s over the slots
        "min_altitude_m": "float64",
    },
    ("run", "algo", "n_elements", "seed"),
    "Why a seed collapses (risjam.protocol.collapse): the final actor on its own flight against the flight envelope.",
)

ABLATION = Table(
    "ablation",
    {
        "point": "string",  # the ablation point's label
        "clock": "bool",
        "terminal": "bool",
        "reward_scale": "float64",
        "pre_activation_weight": "float64",
        "shaping": "string",  # paper | potential
        "terminal_penalty": "float64",
        "gamma": "float64",
        "seed": "int64",
        "duration_s": "float64",
        "episodes": "int64",  # test episodes (nominal jammer)
        "rate": "float64",  # mean rate over the test episodes, bit/s/Hz
        "reached": "float64",  # share of test episodes ending within the goal radius
        "median_distance_m": "float64",
        "closest_bs_m": "float64",  # over the trajectory episodes
        "closest_ris_m": "float64",
        "min_altitude_m": "float64",
        "frozen_share": "float64",  # the test-time collapse rule's statistic (measures.frozen_flights)
        "saturation_last100": "float64",  # |mu| >= 0.99 over all action components, last 100 training episodes
        "accel_saturation_last100": "float64",  # the same, acceleration components
        "train_episodes": "int64",
        "train_s": "float64",  # wall seconds of the run's training (the whole seed ensemble; NaN: not recorded)
        "test_s": "float64",
        "job_s": "float64",  # wall seconds of the whole job, training and test (the sweep's record where older)
    },
    ("point", "seed", "duration_s"),
    "The rate-aligned reward ablation per point, seed and T (risjam.stats.ablation).",
    optional=("accel_saturation_last100", "train_s", "test_s", "job_s"),  # NaN: a run recorded before them
)

ABLATION_SUMMARY = Table(
    "ablation_summary",
    {
        "point": "string",
        "duration_s": "float64",
        "seeds": "int64",
        "rate": "float64",  # mean over seeds
        "rate_lo": "float64",  # Welch 95 % t CI over seeds
        "rate_hi": "float64",
        "reached": "float64",  # mean share of test episodes reaching q_F
        "seeds_reaching": "int64",  # seeds with reached >= 0.5
        "closest_bs_m": "float64",
        "closest_ris_m": "float64",
        "collapsed_seeds": "int64",  # frozen share >= 0.5
        "vs_paper": "float64",  # rate - the paper point's rate
        "vs_paper_lo": "float64",  # Welch 95 % t CI of the difference
        "vs_paper_hi": "float64",
        "vs_paper_p": "float64",
        "verdict": "string",  # higher | lower | inconclusive | reference
    },
    ("point", "duration_s"),
    "The ablation per point and T: means over seeds, and the contrast with the paper's point (risjam.stats.ablation).",
    optional=("rate_lo", "rate_hi", "vs_paper", "vs_paper_lo", "vs_paper_hi", "vs_paper_p"),  # NaN: the reference
)

# --- the rate-aligned learners against the optimum (risjam.stats.aligned; results/aligned/optimum.csv) ---
ALIGNED_OPTIMUM = Table(
    "aligned_optimum",
    {
        "algo": "string",  # a rate-aligned system (<system>-aligned)
        "n_elements": "int64",
        "duration_s": "float64",
        "seeds": "int64",
        "rate": "float64",  # mean over seeds of the mean test rate at the nominal jammer, bit/s/Hz
        "rate_lo": "float64",  # Welch 95 % t CI over seeds
        "rate_hi": "float64",
        "reached": "float64",  # mean share of test episodes ending within the goal radius
        "seeds_reaching": "int64",  # seeds with reached >= 0.5
        "rate_plan": "string",  # the rate-optimal plan of the same N, paper model (run directory; "" if none)
        "rate_plan_rate": "float64",
        "of_rate_plan": "float64",  # rate / rate_plan_rate, and its CI (the plan is a constant)
        "of_rate_plan_lo": "float64",
        "of_rate_plan_hi": "float64",
        "return_plan": "string",  # the return-optimal plan under the aligned reward ("" if not planned)
        "return_plan_rate": "float64",
        "reward_gap": "float64",  # return_plan_rate / rate_plan_rate: how much of the rate the aligned reward asks for
        "return_plan_return": "float64",  # its aligned return (gamma 0.997) from q_0, trajectory episodes
        "learner_return": "float64",  # mean over seeds of the learner's aligned return
        "rate_of_return_plan": "float64",  # rate / return_plan_rate
        "return_of_return_plan": "float64",  # learner_return / return_plan_return
    },
    ("algo", "n_elements", "duration_s"),
    "Per rate-aligned system and T: its rate as a fraction of the rate-optimal plan, and its rate and "
    "aligned return as fractions of the return-optimal plan under the aligned reward.",
    optional=("rate_plan_rate", "of_rate_plan", "of_rate_plan_lo", "of_rate_plan_hi", "return_plan_rate",
              "reward_gap", "return_plan_return", "rate_of_return_plan", "return_of_return_plan", "rate_lo", "rate_hi"),
)

GOAL_REACH = Table(
    "goal_reach",
    {
        "system": "string",
        "algo": "string",
        "n_elements": "int64",
        "duration_s": "float64",
        "seeds": "int64",
        "episodes": "int64",  # test episodes per seed
        "reached": "float64",  # mean over seeds of the fraction of test episodes ending within the goal radius (1b)
        "ci_lo": "float64",  # 95 % two-stage bootstrap CI, clipped to [0, 1] (so [0, 1] for a single learned seed)
        "ci_hi": "float64",
        "seed_min": "float64",  # smallest / largest per-seed fraction
        "seed_max": "float64",
    },
    ("algo", "n_elements", "duration_s"),
    "Which systems respect (1b): per system, the fraction of test episodes reaching q_F at one T.",
)

OPTIMALITY_GAP = Table(
    "optimality_gap",
    {
        "system": "string",
        "algo": "string",
        "n_elements": "int64",
        "duration_s": "float64",
        "seeds": "int64",
        "rate": "float64",  # mean rate over seeds and test episodes at the nominal jammer (bit/s/Hz)
        "planner_rate": "float64",  # Baseline 3's mean rate on the same test episodes
        "fraction": "float64",  # rate / planner_rate
        "ci_lo": "float64",  # 95 % two-stage bootstrap CI of the fraction (-inf, inf for a single learned seed)
        "ci_hi": "float64",
        "seed_min": "float64",  # smallest / largest per-seed rate over planner_rate
        "seed_max": "float64",
        "reached": "float64",  # fraction of test episodes ending within the goal radius (1b)
    },
    ("algo", "n_elements", "duration_s"),
    "Each system's rate at one T as a fraction of Baseline 3's (the planner), with its CI over seeds.",
)

CONVERGENCE = Table(
    "convergence",
    {
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",
        "episodes": "int64",  # training episodes of the seed
        "window": "int64",  # w of the trailing mean
        "max_reward_episode": "int64",  # episode of the largest per-episode reward (the paper's statistic)
        "max_reward": "float64",
        "conv95_episode": "int64",  # first episode where the trailing mean covers 95 % of its initial-to-final rise
        "initial_level": "float64",  # mean reward of the first w episodes
        "final_level": "float64",  # mean reward of the last w episodes
    },
    ("algo", "n_elements", "seed"),
    "Per-seed convergence statistics of the training curves (risjam.stats.statistics.convergence_stats).",
)

# --- beyond-the-paper findings of risjam.stats.findings (findings_*.csv): the REPORT's "Beyond the paper" ---
# CIs: 95 % two-stage bootstrap (training seeds, then paired test episodes); -inf/inf: a learned system with one seed
_FINDINGS_SYSTEM = {"system": "string", "algo": "string", "n_elements": "int64"}  # "td3 N=20", td3, 20
FINDINGS_CSI = Table(
    "findings_csi",
    {
        **_FINDINGS_SYSTEM,  # Baseline 2
        "impairment": "string",  # nmse_db | delay_slots
        "free_system": "string",  # the CSI-free system of test_episodes ("td3 N=40", "straight-cophase N=20")
        "free_algo": "string",
        "free_n_elements": "int64",
        "duration_s": "float64",
        "seeds": "int64",  # Baseline 2's training seeds
        "free_seeds": "int64",
        "episodes": "int64",  # test episodes common to both (paired)
        "grid_lo": "float64",  # best CSI of the grid (smallest level)
        "grid_hi": "float64",  # worst CSI of the grid
        "best_rate": "float64",  # Baseline 2's mean rate at grid_lo
        "free_rate": "float64",  # the CSI-free system's mean rate (nominal jammer)
        "crossover": "float64",  # where Baseline 2's curve falls to free_rate (-inf: at grid_lo already; inf: never)
        "ci_lo": "float64",  # order statistics of the replicates; -inf / inf: outside the grid (or single_seed)
        "ci_hi": "float64",
        "below_at_best": "bool",  # best_rate <= free_rate
        "frac_below_at_best": "float64",  # fraction of replicates already below at grid_lo
        "frac_no_crossover": "float64",  # fraction of replicates never below within the grid
        "single_seed": "bool",  # a learned system has one seed: the CI is unbounded
    },
    ("algo", "n_elements", "impairment", "free_algo", "free_n_elements"),
    "Where a CSI-free system's rate overtakes Baseline 2's under imperfect / outdated CSI (Fig 12).",
)

FINDINGS_PHASE_BITS = Table(
    "findings_phase_bits",
    {
        **_FINDINGS_SYSTEM,
        "trained_phase_bits": "int64",  # b the policy was trained with (0 = continuous)
        "phase_bits": "int64",  # b of the test
        "reference": "string",  # "same policy, continuous phases" or the continuous-trained system at the same b
        "duration_s": "float64",
        "seeds": "int64",
        "reference_seeds": "int64",
        "episodes": "int64",
        "rate": "float64",  # mean rate at phase_bits
        "reference_rate": "float64",
        "diff": "float64",  # rate - reference_rate (paired per seed and episode for the same policy)
        "ci_lo": "float64",
        "ci_hi": "float64",
    },
    ("algo", "n_elements", "trained_phase_bits", "phase_bits", "reference"),
    "Rate lost with b-bit RIS phases, and recovered by training with them (Fig 13).",
)

FINDINGS_JAMMER_MOTION = Table(
    "findings_jammer_motion",
    {
        **_FINDINGS_SYSTEM,
        "jammer_motion": "string",  # gauss_markov | patrol
        "jammer_speed_mps": "float64",
        "jammer_memory": "float64",
        "jammer_patrol_radius_m": "float64",
        "metric": "string",  # mean_rate | final_distance
        "duration_s": "float64",
        "seeds": "int64",
        "episodes": "int64",
        "static": "float64",  # mean of the metric against the static jammer
        "moving": "float64",
        "diff": "float64",  # moving - static, paired per seed and episode
        "ci_lo": "float64",
        "ci_hi": "float64",
    },
    ("algo", "n_elements", "jammer_motion", "jammer_speed_mps", "jammer_memory", "jammer_patrol_radius_m", "metric"),
    "Change of rate and finishing distance against a moving jammer (Fig 14).",
)

FINDINGS_RIS_SIZE = Table(
    "findings_ris_size",
    {
        "algo": "string",  # the phase setting (straight = theta 0, straight-cophase, straight-dinkelbach, baseline2)
        "flight": "string",  # straight | baseline2-N<n> (Baseline 2's trained flight, replayed)
        "n_elements": "int64",
        "n_x": "int64",
        "n_y": "int64",
        "quantity": "string",  # rate | gain over straight (minus theta = 0 on the same flight and episodes)
        "duration_s": "float64",
        "seeds": "int64",
        "episodes": "int64",
        "value": "float64",  # bit/s/Hz
        "ci_lo": "float64",
        "ci_hi": "float64",
        "excludes_zero": "bool",  # the CI excludes 0
    },
    ("algo", "flight", "n_x", "n_y", "quantity"),
    "Rate per RIS size along a fixed flight, and the gain of setting the phases over theta = 0 (Fig 15).",
)

FINDINGS_TABLES = {t.name: t for t in (FINDINGS_CSI, FINDINGS_PHASE_BITS, FINDINGS_JAMMER_MOTION, FINDINGS_RIS_SIZE)}

# --- risjam compare (risjam.stats.compare): a user's systems against each committed one (compare.csv) ---
COMPARE = Table(
    "compare",
    {
        "system_a": "string",  # a system of the compared runs, "<algo or label> N=<n>"
        "run": "string",  # the run directory it was read from
        "system_b": "string",  # a system of the results directory (e.g. "td3 N=20")
        "metric": "string",  # mean_rate (higher is better) | final_distance (lower) | reached (higher; a fraction)
        "duration_s": "float64",  # mission duration T
        "seeds_a": "int64",  # training seeds behind A / B
        "seeds_b": "int64",
        "episodes_a": "int64",  # test episodes per seed at T (the smallest over seeds)
        "episodes_b": "int64",
        "mean_a": "float64",  # mean over seeds of the per-seed mean test metric, nominal jammer
        "mean_b": "float64",
        "diff": "float64",  # mean_a - mean_b
        **VERDICT_COLUMNS,
        "ci_lo_within_seed": "float64",  # A has one learned seed: the CI with it held fixed (episodes resampled)
        "ci_hi_within_seed": "float64",
        "p_better": "float64",  # P(a seed of A beats a seed of B in the metric's better direction), ties 1/2
        "verdict": "string",  # Better | Worse | Inconclusive: the REPORT's rule (Welch CI excludes 0) in that direction
        "verdict_bootstrap": "string",  # the earlier rule's words (bootstrap CI boot_lo, boot_hi excludes 0)
    },
    ("system_a", "run", "system_b", "metric", "duration_s"),
    "One row per (compared system, committed system, metric, T): A - B, its CI, P(A better), verdict.",
    optional=(*VERDICT_NAN, "ci_lo_within_seed", "ci_hi_within_seed"),  # within_seed: NaN unless A has one learned seed
)

FINDINGS_VALIDITY = Table(
    "findings_validity",
    {
        **_FINDINGS_SYSTEM,
        "plan": "string",  # committed | replanned (Baseline 3 planned under the bounded model)
        "model": "string",  # distance | evm | noise | all
        "duration_s": "float64",
        "seeds": "int64",
        "episodes": "int64",  # test episodes common to both models (paired)
        "paper_rate": "float64",  # mean rate under the paper's model (the committed plan for replanned rows)
        "rate": "float64",  # mean rate under the bounded model
        "diff": "float64",  # rate - paper_rate, paired per seed and episode
        "ci_lo": "float64",
        "ci_hi": "float64",
        "ratio": "float64",  # rate / paper_rate
        "paper_reached": "float64",  # fraction of test episodes ending within the goal radius (1b), paper's model
        "reached": "float64",  # the same under the bounded model
        "planner_plan": "string",  # the Baseline 3 plan of the gap: committed | replanned, whichever earns more under
        # the model (both are a local optimiser's plans: lower bounds of the model's optimum); "" without Baseline 3
        "planner_rate": "float64",  # that plan's mean rate under the model (NaN without Baseline 3)
        "fraction": "float64",  # rate / planner_rate: the optimality gap under the bounded model (1 for that plan)
        "fraction_ci_lo": "float64",  # its 95 % two-stage CI (seeds, then paired episodes)
        "fraction_ci_hi": "float64",
    },
    ("algo", "n_elements", "plan", "model", "duration_s"),
    "What each bound of the model does to each system's rate, and its optimality gap under that model (Fig 16).",
    optional=("planner_rate", "fraction", "fraction_ci_lo", "fraction_ci_hi"),
)

VALIDITY_CLAIMS = Table(
    "validity_claims",
    {
        "claim_id": "string",  # as in claims.csv
        "group": "string",
        "statement": "string",
        "metric": "string",
        "duration": "string",
        "system_a": "string",
        "system_b": "string",
        "paper_direction": "string",
        "verdict": "string",  # under the paper's model (claims.csv), by the calibrated rule (Welch CI)
        "diff": "float64",
        "ci_lo": "float64",
        "ci_hi": "float64",
        "p_value": "float64",  # Welch's p (claims.csv)
        "verdict_bootstrap": "string",  # the earlier bootstrap rule's verdict (claims.csv)
        "bounded_verdict": "string",  # the same claim on the test episodes under all bounds; "Not re-tested" for a
        # training-curve claim (the systems were not re-trained)
        "bounded_diff": "float64",
        "bounded_ci_lo": "float64",
        "bounded_ci_hi": "float64",
        "bounded_p_value": "float64",
        "bounded_verdict_bootstrap": "string",  # the earlier rule under all bounds ("Not re-tested" as above)
        "flipped": "bool",  # bounded_verdict differs from verdict
        "cause": "string",  # for a flip: the seeds whose removal from the bounded test restores the paper-model verdict
        # ("system seed k; ..."), or "no single seed"
    },
    ("claim_id",),
    "Each claim's verdict under the paper's model and under the bounded model (all bounds), with the seed behind a flip.",
    optional=("bounded_diff", "bounded_ci_lo", "bounded_ci_hi", "p_value", "bounded_p_value"),  # NaN: not re-tested
)

# --- where each system earns its rate (risjam.stats.findings.ris_proximity): distance to the RIS point q_R ---
RIS_PROXIMITY = Table(
    "ris_proximity",
    {
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",  # training seed of the policy
        "duration_s": "float64",  # mission duration T
        "episodes": "int64",  # trajectory episodes behind the row (nominal jammer)
        "closest_m": "float64",  # min over those episodes and slots of ||q_t - q_R||, m
        "share_2m": "float64",  # fraction of the summed rate earned in slots within 2 m of q_R
        "share_5m": "float64",  # within 5 m
        "share_10m": "float64",  # within 10 m
        "share_20m": "float64",  # within 20 m
    },
    ("algo", "n_elements", "seed", "duration_s"),
    "Per system, seed and T: the flight's closest approach to the RIS and the share of its rate earned near it.",
)

# --- where each system earns its rate, against every node (risjam.stats.proximity; results/node_proximity.csv) ---
NODE_PROXIMITY = Table(
    "node_proximity",
    {
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",  # training seed of the policy
        "duration_s": "float64",  # mission duration T
        "node": "string",  # bs, jammer, ris (distance ||q_t - q_X||) or ground (the altitude z_t above z = 0)
        "episodes": "int64",  # trajectory episodes behind the row (nominal jammer)
        "slots": "int64",  # slots behind the row (episodes x T_w)
        "closest_m": "float64",  # min over those episodes and slots of the distance to the node (ground: min altitude), m
        "share_2m": "float64",  # fraction of the summed rate earned in slots within 2 m of the node
        "share_5m": "float64",  # within 5 m
        "share_10m": "float64",  # within 10 m
        "share_20m": "float64",  # within 20 m
        "slots_10m": "int64",  # slots within 10 m of the node
        "mean_rate": "float64",  # mean rate over the row's slots, bit/s/Hz (beyond 10 m: mean_rate slots
        #                          (1 - share_10m) / (slots - slots_10m))
    },
    ("algo", "n_elements", "seed", "duration_s", "node"),
    "Per system, seed, T and node (BS, jammer, RIS, ground): the flight's closest approach and the share of its rate "
    "earned near the node.",
)

# --- Baseline 3 with a RIS stand-off (risjam.stats.standoff; results/sensitivity/standoff/standoff.csv) ---
STANDOFF = Table(
    "standoff",
    {
        "plan": "string",  # sweep (results/sensitivity/standoff/runs) or committed (results/runs/baseline3-N20)
        "standoff_m": "float64",  # the plan's stand-off from q_R: max(standoff_m, ris_standoff_m) of its settings, m
        "duration_s": "float64",  # mission duration T
        "planner_rate": "float64",  # the plan's mean rate over the test episodes at the nominal jammer (bit/s/Hz)
        "planner_ci_lo": "float64",  # 95 % CI of planner_rate (percentile of its episode bootstrap)
        "planner_ci_hi": "float64",
        "planner_episodes": "int64",  # test episodes behind planner_rate
        "planner_reached": "float64",  # the plan's fraction of test episodes ending within the goal radius (1b)
        "closest_m": "float64",  # the plan's closest approach to q_R over its trajectory episodes and slots, m
        "share_within_10m": "float64",  # share of the plan's summed rate earned in slots within 10 m of q_R
        "system": "string",  # a learned committed system measured against this plan
        "algo": "string",
        "n_elements": "int64",
        "seeds": "int64",
        "rate": "float64",  # its mean rate over seeds and the same test episodes (bit/s/Hz)
        "fraction": "float64",  # rate / planner_rate (the optimality gap, risjam.stats.measures.optimality_gap)
        "ci_lo": "float64",  # 95 % two-stage bootstrap CI of the fraction (seeds, then paired test episodes)
        "ci_hi": "float64",
        "reached": "float64",  # its fraction of test episodes ending within the goal radius (1b)
    },
    ("plan", "standoff_m", "duration_s", "system"),
    "Per Baseline 3 plan (sweep or committed), RIS stand-off, T and learned system: the plan's rate and where it "
    "earns it, and the system's rate as a fraction of the plan's.",
)

# --- the learners' own objective on every committed flight (risjam.stats.returns; results/returns.csv) ---
RETURNS = Table(
    "returns",
    {
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",  # training seed of the policy (0 for a plan or a reference flight)
        "duration_s": "float64",  # mission duration T of the test
        "reward": "string",  # paper (eq-reward) | aligned (potential shaping + terminal penalty, risjam.stats.returns)
        "shaping": "string",  # paper: zeta (d_{t-1} - d_t) | potential: zeta (d_{t-1} - gamma d_t)
        "terminal_penalty": "float64",  # w: the last slot's reward gains -w d_{T_w}
        "gamma": "float64",  # discount of the return (1 = undiscounted) and the gamma of the potential shaping
        "zeta": "float64",  # the run's distance weight (scenario key zeta)
        "episodes": "int64",  # trajectory episodes behind the row (nominal jammer)
        "episode_return": "float64",  # mean over them of sum_{t=1}^{T_w} gamma^{t-1} r_t, from q_0
        "rate_return": "float64",  # the rate's part of it: mean of sum_t gamma^{t-1} R_U^t
        "mean_rate": "float64",  # mean over them of (1/T_w) sum_t R_U^t, bit/s/Hz
        "final_distance": "float64",  # mean over them of ||q_{T_w} - q_F||, m
    },
    ("algo", "n_elements", "seed", "duration_s", "reward", "gamma"),
    "Per system, seed, T and reward: the return from q_0 of the committed test trajectories (the learners' objective).",
)

# --- the gap to the optimum split into the reward's share and the learner's (risjam.stats.gap_split) ---
GAP_SPLIT = Table(
    "gap_split",
    {
        "model": "string",  # the scenario: paper (the default) | bounded (ris_min_distance_m, evm, noise_dbm bounded)
        "algo": "string",  # a learned system (registry.LEARNED, with its -b<b> suffix)
        "n_elements": "int64",
        "duration_s": "float64",
        "seeds": "int64",
        "rate_plan_rate": "float64",  # mean rate of the rate-optimal plan (Baseline 3) on the test episodes, bit/s/Hz
        "return_plan_rate": "float64",  # mean rate of the return-optimal plan on the same episodes
        "reward_gap": "float64",  # return_plan_rate / rate_plan_rate: what the paper's reward asks for
        "rate_plan_return": "float64",  # discounted return of eq-reward from q_0 (gamma 0.99) of the rate-optimal plan
        # (NaN: its test flights are not recorded under the model)
        "return_plan_return": "float64",  # the same of the return-optimal plan
        "learner_return": "float64",  # mean over seeds of the learner's return (NaN: no test steps under the model)
        "return_gap": "float64",  # mean over seeds of return(learner) / return(return-optimal plan)
        "return_gap_min": "float64",  # smallest / largest per-seed value
        "return_gap_max": "float64",
        "learner_rate": "float64",  # mean over seeds of the learner's mean rate on the test episodes
        "rate_gap": "float64",  # mean over seeds of rate(learner) / rate(return-optimal plan): the learner's share
        "rate_gap_min": "float64",
        "rate_gap_max": "float64",
        "rate_vs_rate_plan": "float64",  # learner_rate / rate_plan_rate = reward_gap x learner_rate / return_plan_rate
    },
    ("model", "algo", "n_elements", "duration_s"),
    "Per model, learned system and T: the gap to the rate-optimal plan split into the reward's share (the "
    "return-optimal plan's rate over the rate-optimal plan's) and the learner's (its return and rate over the "
    "return-optimal plan's).",
    optional=("rate_plan_return", "learner_return", "return_gap", "return_gap_min", "return_gap_max"),
)

GAP_FLIGHTS = Table(
    "gap_flights",
    {
        "flight": "string",  # rate-plan | return-plan | learner
        "algo": "string",
        "n_elements": "int64",
        "seed": "int64",
        "duration_s": "float64",
        "episode": "int64",  # the test episode (fading key) of the trajectory
        "t": "float64",
        "x": "float64",
        "y": "float64",
        "z": "float64",
    },
    ("flight", "t"),
    "The flights of the gap split's figure (Fig 17): both plans' and one learner's, slot by slot, at the paper's "
    "model.",
)
RIS_GAIN_OPTIMAL = Table(
    "ris_gain_optimal",
    {
        "model": "string",  # the scenario preset the plans were made on: paper | validated (risjam/presets)
        "algo": "string",  # baseline3 (the planner, one non-learned run per N) or a learned system
        "n_elements": "int64",  # N; 0 = without the RIS (baseline3 N=0: Baseline 1's physics; baseline1)
        "duration_s": "float64",
        "learned": "int64",  # 1: a learned system (CIs over training seeds), 0: the planner (over test episodes)
        "seeds": "int64",
        "episodes": "int64",  # test episodes per seed at the nominal jammer
        "rate": "float64",  # mean rate over seeds and test episodes, bit/s/Hz
        "rate_ci_lo": "float64",  # 95 % CI of the rate: planner, episode bootstrap; learned, Welch t over seeds
        "rate_ci_hi": "float64",
        "final_distance": "float64",  # mean ||q_T - q_F|| over seeds and test episodes, m
        "reached": "float64",  # fraction of test episodes ending within the goal radius (1b)
        "reference": "string",  # the N = 0 system the gain is taken against (baseline3 N=0 | baseline1 N=0); none
        "reference_rate": "float64",  # its rate at the same T (NaN on the reference's own row)
        "gain": "float64",  # RIS gain: rate - reference_rate, bit/s/Hz (NaN on the reference's own row)
        "gain_ci_lo": "float64",  # 95 % CI of the gain (statistics.decide): planner, paired episode bootstrap (the
        "gain_ci_hi": "float64",  # same test episodes); learned, Welch t over the per-seed means
        "gain_p": "float64",  # Welch's two-sided p (learned; NaN for the planner: no seed stage)
        "verdict": "string",  # Gain | Loss | Inconclusive by the REPORT's rule on that CI; none on a reference row
    },
    ("model", "algo", "n_elements", "duration_s"),
    "Per model, system and T: the RIS gain of the optimal flight (the planner at N against its own plan at N = 0) "
    "beside the learners' RIS gains (against Baseline 1), with each side's rate, final distance and goal reach.",
    optional=("reference_rate", "gain", "gain_ci_lo", "gain_ci_hi", "gain_p"),
)

# --- the reproduction retrained under envelope_rule = "project" against the committed one (risjam.stats.envelope) ---
ENVELOPE_SYSTEMS = Table(
    "envelope_systems",
    {
        "algo": "string",  # a system of results/project (learned: retrained; planner, references: flown again)
        "n_elements": "int64",
        "duration_s": "float64",  # the T compared (the training mission, 30 s), nominal jammer
        "seeds": "int64",  # the seeds both trees hold: the committed tree restricted to the project tree's
        "metric": "string",  # mean_rate | final_distance | reached (per-seed test means) | return |
        # return_undiscounted (a learner's eq-reward return from q_0, γ = 0.99 and 1: risjam.stats.returns) |
        # rate_gap | return_gap (mean_rate, return over the return-optimal plan's: gap_split's learner gap) |
        # reward_share (log reward gap / log(reward gap x rate gap); no CI) | frozen_seeds |
        # saturated_seeds (collapsed seeds: collapse.csv's rule; collapse_diagnosis.csv's accel_saturation >= 0.5)
        "scale": "float64",  # the mean over seeds (a count for the *_seeds metrics) under "scale" (committed)
        "project": "float64",  # the same under "project"
        "diff": "float64",  # project - scale
        "ci_lo": "float64",  # 95 % CI of diff: Welch t over per-seed means; paired episode bootstrap without a
        # learner (NaN for counts)
        "ci_hi": "float64",
        "p_value": "float64",  # Welch's two-sided p (NaN for counts)
        "verdict": "string",  # Higher | Lower | Inconclusive (project vs scale, by that CI); none for counts
    },
    ("algo", "n_elements", "duration_s", "metric"),
    "Per system of results/project (made under envelope_rule = \"project\") and metric at T = 30 s: each rule's mean "
    "over the same seeds, project - scale with its CI, and a learned system's collapsed seeds under each rule.",
    optional=("scale", "project", "diff", "ci_lo", "ci_hi", "p_value"),
)

ENVELOPE_CLAIMS = Table(
    "envelope_claims",
    {
        "claim_id": "string",  # a claim of claims.csv that both trees decide (the project tree's systems)
        "group": "string",
        "system_a": "string",
        "system_b": "string",
        "metric": "string",
        "duration": "string",
        "seeds_a": "int64",  # the same seeds in both trees
        "seeds_b": "int64",
        "diff_scale": "float64",  # A - B under "scale" (the committed runs on those seeds)
        "p_scale": "float64",
        "verdict_scale": "string",
        "diff_project": "float64",  # A - B under "project"
        "ci_lo_project": "float64",  # its 95 % CI (the claims' rule: Welch t; the episode bootstrap without a learner)
        "ci_hi_project": "float64",
        "p_project": "float64",
        "verdict_project": "string",
        "moved": "int64",  # 1: the verdicts differ
    },
    ("claim_id",),
    "Per claim both trees decide: its verdict under envelope_rule = \"scale\" (committed) and \"project\", on the "
    "same seeds.",
    optional=("p_scale", "p_project"),
)

#: tables derived from the committed results (not written by reproduce-all), read by name like the beyond tables
DERIVED_TABLES = {t.name: t for t in (GAP_SPLIT, GAP_FLIGHTS, RIS_GAIN_OPTIMAL, ENVELOPE_SYSTEMS, ENVELOPE_CLAIMS)}

# --- the reference check of TD3 / DDPG on Gymnasium tasks beside Stable-Baselines3 (issue #30 item 3;
# risjam.protocol.reference_tasks, risjam.stats.reference; results/reference/) ---
REFERENCE_EVAL = Table(
    "reference_eval",
    {
        "impl": "string",  # ours (risjam.systems.td3) | sb3 (Stable-Baselines3)
        "algo": "string",  # td3 | ddpg
        "task": "string",  # the Gymnasium id, e.g. Pendulum-v1
        "seed": "int64",
        "step": "int64",  # env steps of training before the evaluation (0: the initial policy)
        "eval_return": "float64",  # mean undiscounted return of the deterministic evaluation episodes
        "episodes": "int64",  # evaluation episodes behind eval_return (episode j from reset(seed=1000000 + j))
    },
    ("impl", "algo", "task", "seed", "step"),
    "One row per (implementation, algorithm, task, seed, evaluation): the learning curves of the reference check.",
)

REFERENCE_FINAL = Table(
    "reference_final",
    {
        "task": "string",
        "algo": "string",
        "impl": "string",
        "metric": "string",  # final: mean of a seed's last 3 evaluations | curve: mean of all its evaluations after step 0
        "seeds": "int64",
        "steps": "int64",  # the step budget per seed
        "mean": "float64",  # mean over seeds of the per-seed metric (undiscounted return)
        "sd": "float64",  # standard deviation over seeds (ddof 1)
        "ci_lo": "float64",  # 95 % Welch (one-sample t) CI of the mean over seeds
        "ci_hi": "float64",
        "worst_seed": "float64",  # smallest / largest per-seed value
        "best_seed": "float64",
    },
    ("task", "algo", "impl", "metric"),
    "Per task, algorithm, implementation and metric: the reference check's return over seeds with its CI.",
    optional=("sd",),  # NaN with one seed (its CI is then unbounded)
)

REFERENCE_DIFF = Table(
    "reference_diff",
    {
        "task": "string",
        "algo": "string",
        "metric": "string",  # final | curve, as in reference_final
        "seeds_ours": "int64",
        "seeds_sb3": "int64",
        "ours": "float64",  # mean over seeds, ours
        "sb3": "float64",  # mean over seeds, Stable-Baselines3
        "diff": "float64",  # ours - sb3
        "ci_lo": "float64",  # 95 % Welch CI of the difference over per-seed values
        "ci_hi": "float64",
        "p_value": "float64",  # Welch's two-sided p
        "p_perm": "float64",  # exact two-sample permutation p over the seeds
        "verdict": "string",  # ours higher | ours lower | no difference detected (the CI's position against 0)
    },
    ("task", "algo", "metric"),
    "Per task, algorithm and metric: ours - Stable-Baselines3 with its Welch CI and p.",
    optional=("p_value", "p_perm"),  # NaN with one seed a side
)
#: the reference check's tables (results/reference/)
REFERENCE_TABLES = {t.name: t for t in (REFERENCE_EVAL, REFERENCE_FINAL, REFERENCE_DIFF)}
