"""Gathering: the run directories under a path, the test of each run, and their tables concatenated.

The one home of what ``plot``, ``reproduce-all`` and ``sweep`` read.  A *source* is

* a run directory (``config.json``, ``train.csv``, ``test/…csv``),
* a test directory of a run (``<run>/test*/`` with ``test_config.json``): that run with that test,
* a gathered reproduction: a results directory whose ``gathered.json`` (:data:`INDEX`, written by reproduce-all and
  :func:`compact`) lists the runs and tests it is made of, whose train / test tables are gathered from them on the fly
  (each table is stored once, in its run); or, in the old layout, one holding ``train.csv`` / ``test_episodes.csv``
  / ``test_steps.csv`` / ``sweep.csv`` at its top, read as they are; or
* any directory holding run directories at any depth (``runs/``, a sweep's ``runs/<system>/<point>/``).

A run's tests live in ``test/`` and, when a test with other settings was asked for while ``test/`` existed, in
``test-<settings>/`` (:meth:`ProtocolSettings.dir_name`); nothing replaces an existing test.  :func:`pick_test`
chooses one deterministically: the one with the requested settings, or without a request ``test/``, else the first
``test-*`` by name.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.storage.rundir import DONE, read_config
from risjam.storage.schema import (BEYOND_TABLES, DERIVED_TABLES, LANDMARKS, TABLES, TEST_EPISODES, TEST_STEPS, TRAIN,
                                   has_table, read_sweep, read_table, write_table)

SWEEP = "sweep"  # the key of a sweep.csv in a tables mapping (as in risjam.figures.render)

TEST_CONFIG = "test_config.json"
#: the list of (run, test) directories a results directory's train / test tables are gathered from
INDEX = "gathered.json"
#: files at the top of a gathered reproduction (any one of them makes a directory one; tables also as .csv.gz)
GATHERED = (INDEX, "train.csv", "test_episodes.csv", "test_steps.csv", "sweep.csv")
#: the tables gathered from runs, by the file name of their old-layout copy at the top of a results directory
RUN_TABLES = {"train": TRAIN, "test_episodes": TEST_EPISODES, "test_steps": TEST_STEPS}
Echo = Callable[[str], None]


@dataclass(frozen=True)
class ProtocolSettings:
    """The settings of one run of the test protocol (what ``test_config.json`` records)."""

    durations_s: tuple[float, ...]
    episodes: int
    jammers: tuple[tuple[float, float], ...]
    trajectory_episodes: int

    @classmethod
    def of(cls, durations_s: Sequence[float], episodes: int, jammers: Sequence[Sequence[float]],
           trajectory_episodes: int) -> "ProtocolSettings":
        return cls(tuple(float(t) for t in durations_s), int(episodes),
                   tuple((float(x), float(y)) for x, y in jammers), int(trajectory_episodes))

    @classmethod
    def read(cls, test_dir: Path) -> "ProtocolSettings | None":
        """The settings recorded in ``test_dir/test_config.json``; None if absent or unreadable."""
        try:
            d = json.loads((Path(test_dir) / TEST_CONFIG).read_text())
            return cls.of(d["durations_s"], d["episodes"], d["jammers"], d["trajectory_episodes"])
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def test_options(self) -> str:
        """The ``risjam test`` options that fly these settings."""
        durations = ",".join(f"{t:g}" for t in self.durations_s)
        jammers = "".join(f" --jammer={x:g},{y:g}" for x, y in self.jammers)
        return f"--durations {durations} --episodes {self.episodes} --trajectories {self.trajectory_episodes}{jammers}"

    def difference(self, other: "ProtocolSettings") -> str:
        """The first setting in which ``other`` differs from these, as "name other (not self)"; "" if none."""
        for f in fields(self):
            mine, theirs = getattr(self, f.name), getattr(other, f.name)
            if mine != theirs:
                return f"{f.name} {_plain(theirs)} (not {_plain(mine)})"
        return ""

    def dir_name(self) -> str:
        """``test-<episodes>ep-<durations>T-<jammers>jam-<hash>``: readable, and unique for the full settings."""
        digest = hashlib.sha1(json.dumps([self.durations_s, self.episodes, self.jammers,
                                          self.trajectory_episodes]).encode()).hexdigest()[:6]
        return f"test-{self.episodes}ep-{len(self.durations_s)}T-{len(self.jammers)}jam-{digest}"


def _plain(value: Any) -> str:
    """A setting as it reads in an error: 30 not 30.0, nested sequences in brackets."""
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_plain(v) for v in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class GatheredRun:
    """One run directory, its config.json, and the test directory gathered from it (None: no test)."""

    path: Path
    config: dict[str, Any]
    test_dir: Path | None


def is_run_dir(path: Path) -> bool:
    return (Path(path) / "config.json").is_file()


def is_gathered(path: Path) -> bool:
    path = Path(path)
    return not is_run_dir(path) and any(has_table(path / name) for name in GATHERED)


def find_runs(root: str | os.PathLike) -> list[Path]:
    """``root`` if it is a run directory, else every run directory beneath it (not descending into runs), sorted."""
    root = Path(root)
    if is_run_dir(root):
        return [root]
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        if "config.json" in filenames and Path(dirpath) != root:
            found.append(Path(dirpath))
            dirnames[:] = []
        else:
            dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
    return sorted(found)


def tests_of(run: Path) -> list[Path]:
    """The run's test directories holding test tables: ``test/`` first, then ``test-*`` by name."""
    run = Path(run)
    cands = [run / "test", *sorted(p for p in run.glob("test-*") if p.is_dir())]
    return [d for d in cands if has_table(d / "episodes.csv") and has_table(d / "steps.csv")]


def pick_test(run: Path, settings: ProtocolSettings | None = None, complete_only: bool = False) -> Path | None:
    """The run's test directory with ``settings`` (None: ``test/``, else the first ``test-*`` by name); with
    ``complete_only`` only a test holding its DONE marker counts.  None when there is none."""
    cands = [d for d in tests_of(run) if not complete_only or (d / DONE).is_file()]
    if settings is not None:
        cands = [d for d in cands if ProtocolSettings.read(d) == settings]
    return cands[0] if cands else None


def test_target(run: Path, settings: ProtocolSettings) -> Path:
    """Where a test with ``settings`` belongs: an existing test directory with those settings, else ``test/`` if
    the run has none yet, else its own ``test-<settings>/`` (an existing test is never replaced)."""
    run = Path(run)
    same = pick_test(run, settings)
    if same is not None:
        return same
    default = run / "test"
    if not default.exists() or not any(default.iterdir()):
        return default
    return run / settings.dir_name()


def gather(sources: Sequence[str | os.PathLike], settings_for: Callable[[GatheredRun], ProtocolSettings | None]
           | None = None, complete_only: bool = False) -> list[GatheredRun]:
    """Every run under ``sources`` (see the module docstring), in source order, each with the test :func:`pick_test`
    chooses.  ``settings_for(run)`` may ask for a test with given settings: a run without one is left out.
    ``complete_only``: only tests holding their DONE marker, and runs without such a test are left out."""
    out: list[GatheredRun] = []
    for source in map(Path, sources):
        if (source / TEST_CONFIG).is_file() and is_run_dir(source.parent):  # a test directory: its run, that test
            out.append(GatheredRun(source.parent, read_config(source.parent), source))
            continue
        if not source.is_dir():
            raise RisjamError(f"{source}: no such directory")
        for path in find_runs(source):
            bare = GatheredRun(path, read_config(path), None)
            want = settings_for(bare) if settings_for is not None else None
            test = pick_test(path, want, complete_only)
            if test is None and (want is not None or complete_only):
                continue
            out.append(GatheredRun(path, bare.config, test))
    return out


def landmarks(scenario) -> pd.DataFrame:
    """The landmarks table of a scenario: start, goal, bs, jammer, ris; ground carries the floor z_min in z (no
    ground row for a run recorded before the floor existed, whose z_min is the legacy "none")."""
    from risjam.scenario import LEGACY_VALUES

    pts = {"start": scenario.q_start, "goal": scenario.q_goal, "bs": scenario.q_bs, "jammer": scenario.q_jammer,
           "ris": scenario.q_ris}
    if scenario.z_min_m > LEGACY_VALUES["z_min_m"]:
        pts["ground"] = [0.0, 0.0, scenario.z_min_m]  # the altitude floor: only its z matters
    return pd.DataFrame([{"name": k, "x": float(v[0]), "y": float(v[1]), "z": float(v[2])} for k, v in pts.items()])


def run_landmarks(run: GatheredRun) -> pd.DataFrame:
    from risjam.scenario import scenario_from_record

    try:
        return landmarks(scenario_from_record(run.config["scenario"]))
    except (KeyError, TypeError, RisjamError) as exc:
        raise RisjamError(f"{run.path / 'config.json'}: no complete scenario ({exc})") from None


def _concat(frames: list[tuple[Path, pd.DataFrame]], table, what: str) -> pd.DataFrame | None:
    """The frames concatenated; two sources holding the same rows (the same system and seed) are an error."""
    if not frames:
        return None
    df = pd.concat([f for _, f in frames], ignore_index=True)
    dup = df.duplicated(list(table.key), keep=False)
    if dup.any():
        row = df[dup].iloc[0]
        owners = [str(p) for p, f in frames if ((f.algo == row.algo) & (f.n_elements == row.n_elements)
                                                 & (f.seed == row.seed)).any()]
        raise RisjamError(f"{' and '.join(owners[:2])} both hold {what} rows of {row.algo} N={row.n_elements} "
                          f"seed {row.seed}: plot them separately")
    return df


def tables(runs: Sequence[GatheredRun], echo: Echo | None = None,
           names: Sequence[str] = ("train", "test_episodes", "test_steps")) -> dict[str, pd.DataFrame]:
    """The runs' train, test_episodes, test_steps tables (those in ``names``) concatenated (in run order), and the
    landmarks of the first run's scenario (``echo`` notes runs whose landmarks differ)."""
    parts: dict[str, list[tuple[Path, pd.DataFrame]]] = {"train": [], "test_episodes": [], "test_steps": []}
    for run in runs:
        if "train" in names and has_table(run.path / "train.csv"):
            parts["train"].append((run.path, read_table(run.path / "train.csv", TRAIN)))
        if run.test_dir is not None:
            jammer = _jammer(run)
            if "test_episodes" in names:
                parts["test_episodes"].append((run.test_dir, read_table(run.test_dir / "episodes.csv",
                                                                        TEST_EPISODES, jammer)))
            if "test_steps" in names:
                parts["test_steps"].append((run.test_dir, read_table(run.test_dir / "steps.csv", TEST_STEPS,
                                                                     jammer)))
    out = {name: df for name, rows in parts.items()
           if (df := _concat(rows, {"train": TRAIN, "test_episodes": TEST_EPISODES, "test_steps": TEST_STEPS}[name],
                             name)) is not None}
    if runs:
        marks = run_landmarks(runs[0])
        out[LANDMARKS.name] = marks
        other = [r.path for r in runs[1:] if not _same_landmarks(run_landmarks(r), marks)]
        if other and echo is not None:
            echo(f"note: {other[0]}{' and others' if len(other) > 1 else ''} has other scenario landmarks than "
                 f"{runs[0].path}; the figures show those of {runs[0].path}")
    return out


def _jammer(run: GatheredRun) -> tuple[float, float] | None:
    try:
        q = run.config["scenario"]["q_jammer"]
        return float(q[0]), float(q[1])
    except (KeyError, TypeError, IndexError):
        return None


def _same_landmarks(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    m = a.merge(b, on="name", how="outer", suffixes=("_a", "_b"))
    return bool(np.allclose(m[["x_a", "y_a", "z_a"]].to_numpy(float), m[["x_b", "y_b", "z_b"]].to_numpy(float),
                            equal_nan=False))


def load(sources: Sequence[str | os.PathLike], echo: Echo | None = None) -> dict[str, pd.DataFrame]:
    """The tidy tables of ``sources`` for plotting: gathered reproductions as they are, runs gathered with
    :func:`gather` / :func:`tables`; the tables of several sources concatenated (landmarks: the first's)."""

    pieces: list[tuple[Path, dict[str, pd.DataFrame]]] = []
    for source in map(Path, sources):
        if is_gathered(source):
            pieces.append((source, read_results(source)))
        else:
            runs = gather([source])
            if not runs:
                raise RisjamError(f"{source}: neither a run directory (config.json), a directory of runs, nor a "
                                  "gathered results directory (train.csv, test_episodes.csv, test_steps.csv)")
            pieces.append((source, tables(runs, echo)))
    if len(pieces) == 1:
        return pieces[0][1]
    from risjam.storage.schema import BEYOND_TABLES, TABLES

    known = {**TABLES, **BEYOND_TABLES}
    out: dict[str, pd.DataFrame] = {}
    for name in dict.fromkeys(n for _, p in pieces for n in p):
        have = [(src, p[name]) for src, p in pieces if name in p]
        if name == LANDMARKS.name or name not in known:  # landmarks (and a sweep table): the first source's
            out[name] = have[0][1]
        else:
            out[name] = _concat(have, known[name], name)
    return out


def write_tables(tabs: Mapping[str, pd.DataFrame], out: Path) -> list[Path]:
    """``out/{train,test_episodes,test_steps,landmarks}.csv`` (those present), each atomically."""
    from risjam.storage.schema import TABLES

    return [write_table(tabs[name], Path(out) / f"{name}.csv", TABLES[name]) for name in
            ("train", "test_episodes", "test_steps", "landmarks") if name in tabs]


def write_index(out: str | os.PathLike, runs: Sequence[GatheredRun]) -> Path:
    """``out/gathered.json``: the (run, test) directories, relative to ``out``, that ``out``'s train / test tables
    are gathered from, in order (:func:`gathered_tables`); written atomically."""
    from risjam.storage.atomic import atomic_write_text

    out = Path(out)
    entries = [{"run": Path(os.path.relpath(r.path, out)).as_posix(),
                "test": r.test_dir.name if r.test_dir is not None else None} for r in runs]
    atomic_write_text(out / INDEX, json.dumps({"runs": entries}, indent=1) + "\n")
    return out / INDEX


#: what two runs of one system may differ in: provenance, the seeds, and the profile's settings that do not shape
#: training (its name, checkpoints, test settings -- the tests are compared on their own --, later fields)
_SEED_FREE = ("risjam_version", "git_commit")
_TRAINING_PROFILE = ("episodes", "warmup_steps")


def system_key(config: Mapping[str, Any]) -> dict[str, Any]:
    """A run's config without what more seeds of the same system may change (:data:`_SEED_FREE`; of the profile only
    :data:`_TRAINING_PROFILE` is kept)."""
    from risjam.scenario import scenario_from_record

    d = {k: v for k, v in config.items() if k not in _SEED_FREE}
    d["profile"] = {k: v for k, v in dict(d.get("profile", {})).items() if k in _TRAINING_PROFILE}
    if "scenario" in d:  # keys a record predates take their legacy values, as when the run is read
        d["scenario"] = json.loads(json.dumps(scenario_from_record(d["scenario"]).to_dict(), default=list))
    return d


def _first_difference(a: Mapping[str, Any], b: Mapping[str, Any], where: str = "") -> str | None:
    """The dotted name of the first key in which two config dicts differ (None: equal)."""
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, Mapping) and isinstance(vb, Mapping):
            sub = _first_difference(va, vb, f"{where}{k}.")
            if sub:
                return sub
        elif va != vb:
            return f"{where}{k} ({va!r} vs {vb!r})"
    return None


def more_seeds(runs: Sequence[GatheredRun]) -> set[Path]:
    """The runs of ``runs`` that add seeds to a system listed before them (the same config but provenance and seeds,
    as :func:`add_seeds` lists them): every run of a system but its first."""
    seen: list[dict[str, Any]] = []
    out: set[Path] = set()
    for run in runs:
        key = system_key(run.config)
        if key in seen:
            out.add(run.path)
        else:
            seen.append(key)
    return out


def add_seeds(results: str | os.PathLike, run_dirs: Sequence[str | os.PathLike], echo: Echo | None = None) -> Path:
    """Add run directories that train more seeds of systems already in ``results/gathered.json`` to the index, each
    right after the last run of its system, so that every table gathered from ``results`` (claims, figures,
    returns) has those seeds too.  Everything is checked before the index is written (atomically):

    * each run lies inside ``results`` (the index holds relative paths), has a complete test (its DONE marker), and
      is not listed yet;
    * its config equals that of an indexed run in everything but provenance and the profile's seeds (scenario,
      hyperparameters, episodes, label), and it has a complete test with that run's protocol settings (the one
      listed);
    * its seeds are disjoint from those of every indexed run of that system, and from the other runs added.

    The committed runs are not touched.  Returns the index path."""
    results = Path(results)
    runs = indexed_runs(results)
    if runs is None:
        raise RisjamError(f"{results}: no {INDEX} to add seeds to")
    listed = {r.path.resolve() for r in runs}
    indexed_keys = [system_key(r.config) for r in runs]
    added: list[tuple[GatheredRun, dict[str, Any]]] = []  # each new run with its system key
    for run_dir in map(Path, run_dirs):
        if not is_run_dir(run_dir):
            raise RisjamError(f"{run_dir}: not a run directory (no config.json)")
        if results.resolve() not in run_dir.resolve().parents:
            raise RisjamError(f"{run_dir}: not inside {results} (the index lists paths relative to it)")
        if run_dir.resolve() in listed:
            raise RisjamError(f"{run_dir}: already in {results / INDEX}")
        if pick_test(run_dir, complete_only=True) is None:
            raise RisjamError(f"{run_dir}: no complete test (risjam test --run {run_dir})")
        config = read_config(run_dir)
        key = system_key(config)
        same = [r for r, k in zip(runs, indexed_keys) if k == key]
        if not same:
            peers = [r for r in runs if r.config.get("algo") == config.get("algo")
                     and r.config.get("n_elements") == config.get("n_elements")]
            why = (f"it differs from {peers[0].path.name} in {_first_difference(system_key(peers[0].config), key)}"
                   if peers else f"no indexed run of {config.get('algo')} N={config.get('n_elements')}")
            raise RisjamError(f"{run_dir}: not more seeds of an indexed system: {why}")
        want = next((ProtocolSettings.read(r.test_dir) for r in same if r.test_dir is not None), None)
        test = pick_test(run_dir, want, complete_only=True)  # the run's test with its system's protocol settings
        if test is None:
            # want is set here (without it any complete test would do, and one exists)
            have = ProtocolSettings.read(pick_test(run_dir, complete_only=True))
            why = f": its test has {want.difference(have)}" if have is not None else ""
            raise RisjamError(f"{run_dir}: no complete test with the protocol settings of {same[0].path.name}'s"
                              f"{why}; run risjam test --run {run_dir} {want.test_options()}")
        seeds = set(config["profile"]["seeds"])
        for other in [*same, *(a for a, k in added if k == key)]:
            common = seeds & set(other.config["profile"]["seeds"])
            if common:
                raise RisjamError(f"{run_dir}: seeds {sorted(common)} are already in {other.path}")
        added.append((GatheredRun(run_dir, config, test), key))
    out, keys = list(runs), list(indexed_keys)
    for new, key in added:
        last = max(i for i, k in enumerate(keys) if k == key)
        out.insert(last + 1, new)
        keys.insert(last + 1, key)
        if echo:
            echo(f"added {new.path} (seeds {new.config['profile']['seeds']}, test {new.test_dir.name})")
    return write_index(results, out)


def listed_runs(results: str | os.PathLike) -> list[Path]:
    """The run directories ``results/gathered.json`` lists, in its order; [] without a readable index (which
    reproduce-all then writes anew)."""
    try:
        return [Path(results) / str(e["run"]) for e in json.loads((Path(results) / INDEX).read_text())["runs"]]
    except (OSError, ValueError, KeyError, TypeError):
        return []


def indexed_runs(results: str | os.PathLike) -> list[GatheredRun] | None:
    """The runs and tests listed in ``results/gathered.json``; None without one.  A listed run or test that is
    missing, or a corrupt index, is a RisjamError."""
    path = Path(results) / INDEX
    if not path.is_file():
        return None
    try:
        entries = [(str(e["run"]), e["test"]) for e in json.loads(path.read_text())["runs"]]
    except (ValueError, KeyError, TypeError) as exc:
        raise RisjamError(f"corrupt {path}: {exc}") from None
    runs = []
    for run, test in entries:
        run_dir = Path(results) / run
        test_dir = run_dir / test if test else None
        if test_dir is not None and not (has_table(test_dir / "episodes.csv") and has_table(test_dir / "steps.csv")):
            raise RisjamError(f"{path} lists {test_dir}, which holds no test tables")
        runs.append(GatheredRun(run_dir, read_config(run_dir), test_dir))
    return runs


def gathered_tables(results: str | os.PathLike, names: Sequence[str] = tuple(RUN_TABLES),
                    echo: Echo | None = None) -> dict[str, pd.DataFrame]:
    """The train / test_episodes / test_steps tables (those in ``names``) of a results directory: gathered on the
    fly from the runs its ``gathered.json`` lists, else (the old layout) read from its top; absent ones absent."""
    results = Path(results)
    runs = indexed_runs(results)
    if runs is not None:
        tabs = tables(runs, echo, names) if runs else {}
        return {n: tabs[n] for n in names if n in tabs}
    return {n: read_table(results / f"{n}.csv", RUN_TABLES[n]) for n in names if has_table(results / f"{n}.csv")}


def gathered_table(results: str | os.PathLike, name: str) -> pd.DataFrame | None:
    """One table of :func:`gathered_tables` (``train``, ``test_episodes`` or ``test_steps``); None if absent."""
    return gathered_tables(results, (name,)).get(name)


@dataclass
class Compacted:
    """What :func:`compact` did: files compressed (CSV -> .csv.gz), gathered duplicates removed, and duplicates
    kept (with the reason)."""

    compressed: list[Path]
    removed: list[Path]
    kept: dict[Path, str]


def compact(root: str | os.PathLike, echo: Echo | None = None) -> Compacted:
    """Convert a results directory in place to the light layout without changing any number.

    1. Every ``*.csv`` under ``root`` larger than :data:`risjam.storage.schema.COMPRESS_ABOVE` becomes ``*.csv.gz`` holding
       the same bytes (deterministic gzip, :func:`risjam.storage.schema.csv_bytes`); the CSV is removed only after the
       .gz reads back equal to it (``assert_frame_equal``, exact).
    2. The gathered top-level ``train`` / ``test_episodes`` / ``test_steps`` tables of a reproduction are compared,
       exactly and in row order, with the same tables gathered from ``root/runs`` (each run's default test, in the
       order of the systems' first rows); if all are equal, ``gathered.json`` is written and they are removed, else
       they are kept with the reason.  Running it again does nothing.
    """
    from risjam.storage.schema import COMPRESS_ABOVE, GZ, csv_bytes
    from risjam.storage.atomic import atomic_write_bytes

    root = Path(root)
    if not root.is_dir():
        raise RisjamError(f"{root}: no such directory")
    say = echo or (lambda _: None)
    done = Compacted([], [], {})
    top = {root / f"{n}.csv" for n in RUN_TABLES}
    for path in sorted(root.rglob("*.csv")):
        if path in top or any(p.startswith(".") for p in path.relative_to(root).parts):
            continue
        if path.stat().st_size <= COMPRESS_ABOVE:
            continue
        packed = path.with_name(path.name + GZ)
        atomic_write_bytes(packed, csv_bytes(path.read_bytes().decode(), True))
        try:
            pd.testing.assert_frame_equal(pd.read_csv(packed), pd.read_csv(path), check_exact=True)
        except AssertionError as exc:
            packed.unlink()
            raise RisjamError(f"{packed} does not read back equal to {path}, kept the CSV: "
                              f"{' '.join(str(exc).split())[:200]}") from None
        path.unlink()
        done.compressed.append(packed)
        say(f"compressed {path} -> {packed.name}")
    present = [n for n in RUN_TABLES if has_table(root / f"{n}.csv")]
    if present and not (root / INDEX).is_file():
        _drop_gathered(root, present, done, say)
    return done


def rows_system(run: GatheredRun) -> tuple[str, int]:
    """(algo column, n_elements) of a run's rows, from its config.json."""
    from risjam.storage.rundir import system_of
    from risjam.storage.schema import system_name

    algo, n = system_of(run.config)
    label = run.config.get("label") or system_name(algo, int(run.config["scenario"].get("phase_bits", 0) or 0))
    return str(label), int(n)


def _drop_gathered(root: Path, present: list[str], done: Compacted, say: Echo) -> None:
    """Step 2 of :func:`compact`."""
    from risjam.storage.schema import table_file

    top = {n: read_table(root / f"{n}.csv", RUN_TABLES[n]) for n in present}
    runs = gather([root / "runs"]) if (root / "runs").is_dir() else []
    order: dict[tuple[str, int], int] = {}  # system -> rank of its first rows in the gathered tables
    for name in ("test_episodes", "train", "test_steps"):
        if name in top:
            for algo, n in top[name][["algo", "n_elements"]].drop_duplicates().itertuples(index=False):
                order.setdefault((str(algo), int(n)), len(order))
    chosen = sorted((r for r in runs if rows_system(r) in order), key=lambda r: (order[rows_system(r)], str(r.path)))
    mine = tables(chosen, names=present) if chosen else {}
    for name in present:
        path = table_file(root / f"{name}.csv")
        try:
            if name not in mine:
                raise AssertionError("no run under runs/ holds its rows")
            pd.testing.assert_frame_equal(mine[name], top[name], check_exact=True)
        except AssertionError as exc:
            reason = " ".join(str(exc).split())[:200]
            for other in present:
                done.kept[table_file(root / f"{other}.csv")] = f"{name} differs from its runs' tables: {reason}"
            say(f"kept {path}: not equal to the tables gathered from {root / 'runs'} ({reason})")
            return
    write_index(root, chosen)
    for name in present:
        path = table_file(root / f"{name}.csv")
        path.unlink()
        done.removed.append(path)
        say(f"removed {path}: equal to the tables gathered from {root / 'runs'} (listed in {INDEX})")


def add_nominal(root: str | os.PathLike) -> list[Path]:
    """Rewrite, atomically, every test table under ``root`` that lacks the ``nominal`` column with it derived
    (:func:`risjam.storage.schema.read_table`); every other column is written as before.  Returns the rewritten files."""
    from risjam.storage.schema import TABLES

    names = {"test_episodes.csv": "test_episodes", "test_steps.csv": "test_steps", "episodes.csv": "test_episodes",
             "steps.csv": "test_steps"}
    done = []
    from risjam.storage.schema import plain_path

    for path in sorted([*Path(root).rglob("*.csv"), *Path(root).rglob("*.csv.gz")]):
        name = plain_path(path).name
        table = names.get(name)
        if table is None or (name in ("episodes.csv", "steps.csv") and not path.parent.name.startswith("test")):
            continue
        if "nominal" in pd.read_csv(path, nrows=0).columns:
            continue
        done.append(write_table(read_table(path, TABLES[table]), path, TABLES[table]))
    return done


def _main(argv: Sequence[str] | None = None) -> None:
    """``python -m risjam.storage.gather --add-nominal DIR``: the nominal column for the test tables under DIR."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m risjam.storage.gather", description=_main.__doc__)
    ap.add_argument("--add-nominal", type=Path, required=True, metavar="DIR")
    args = ap.parse_args(argv)
    try:
        for path in add_nominal(args.add_nominal):
            print(f"wrote {path}")
    except RisjamError as exc:
        print(f"risjam: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":  # pragma: no cover
    _main()


def read_results(results_dir: str | os.PathLike, names: Iterable[str] | None = None) -> dict[str, pd.DataFrame]:
    """The tidy tables present in a results directory (all, or those in ``names``), by table name (``sweep`` for
    ``sweep.csv``); absent files are simply absent, a corrupt one raises :class:`RisjamError`."""
    results_dir = Path(results_dir)
    wanted = None if names is None else set(names)
    out: dict[str, pd.DataFrame] = {}
    for table in (*TABLES.values(), *BEYOND_TABLES.values(), *DERIVED_TABLES.values()):
        path = results_dir / f"{table.name}.csv"  # or .csv.gz; train / test tables: gathered from the runs
        if (wanted is None or table.name in wanted) and table.name not in RUN_TABLES and has_table(path):
            out[table.name] = read_table(path, table)
    out.update(gathered_tables(results_dir, [n for n in RUN_TABLES if wanted is None or n in wanted]))
    if (wanted is None or SWEEP in wanted) and has_table(results_dir / "sweep.csv"):
        out[SWEEP] = read_sweep(results_dir / "sweep.csv")
    return out
