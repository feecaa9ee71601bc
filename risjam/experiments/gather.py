"""Gathering: the run directories under a path, the test of each run, and their tables concatenated.

The one home of what ``plot``, ``reproduce-all`` and ``sweep`` read.  A *source* is

* a run directory (``config.json``, ``train.csv``, ``test/…csv``),
* a test directory of a run (``<run>/test*/`` with ``test_config.json``): that run with that test,
* a gathered reproduction (``train.csv`` / ``test_episodes.csv`` / ``test_steps.csv`` / ``sweep.csv`` at its top),
  read as it is, or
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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.experiments.rundir import DONE, read_config
from risjam.schema import LANDMARKS, TEST_EPISODES, TEST_STEPS, TRAIN, read_table, write_table

TEST_CONFIG = "test_config.json"
#: files at the top of a gathered reproduction (any one of them makes a directory one)
GATHERED = ("train.csv", "test_episodes.csv", "test_steps.csv", "sweep.csv")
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

    def dir_name(self) -> str:
        """``test-<episodes>ep-<durations>T-<jammers>jam-<hash>``: readable, and unique for the full settings."""
        digest = hashlib.sha1(json.dumps([self.durations_s, self.episodes, self.jammers,
                                          self.trajectory_episodes]).encode()).hexdigest()[:6]
        return f"test-{self.episodes}ep-{len(self.durations_s)}T-{len(self.jammers)}jam-{digest}"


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
    return not is_run_dir(path) and any((path / name).is_file() for name in GATHERED)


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
    return [d for d in cands if (d / "episodes.csv").is_file() and (d / "steps.csv").is_file()]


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


def tables(runs: Sequence[GatheredRun], echo: Echo | None = None) -> dict[str, pd.DataFrame]:
    """The runs' train, test_episodes, test_steps tables concatenated (in run order), and the landmarks of the
    first run's scenario (``echo`` notes runs whose landmarks differ)."""
    parts: dict[str, list[tuple[Path, pd.DataFrame]]] = {"train": [], "test_episodes": [], "test_steps": []}
    for run in runs:
        if (run.path / "train.csv").is_file():
            parts["train"].append((run.path, read_table(run.path / "train.csv", TRAIN)))
        if run.test_dir is not None:
            jammer = _jammer(run)
            parts["test_episodes"].append((run.test_dir, read_table(run.test_dir / "episodes.csv", TEST_EPISODES,
                                                                    jammer)))
            parts["test_steps"].append((run.test_dir, read_table(run.test_dir / "steps.csv", TEST_STEPS, jammer)))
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
    from risjam.figures.render import read_results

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
    from risjam.schema import BEYOND_TABLES, TABLES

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
    from risjam.schema import TABLES

    return [write_table(tabs[name], Path(out) / f"{name}.csv", TABLES[name]) for name in
            ("train", "test_episodes", "test_steps", "landmarks") if name in tabs]


def add_nominal(root: str | os.PathLike) -> list[Path]:
    """Rewrite, atomically, every test table under ``root`` that lacks the ``nominal`` column with it derived
    (:func:`risjam.schema.read_table`); every other column is written as before.  Returns the rewritten files."""
    from risjam.schema import TABLES

    names = {"test_episodes.csv": "test_episodes", "test_steps.csv": "test_steps", "episodes.csv": "test_episodes",
             "steps.csv": "test_steps"}
    done = []
    for path in sorted(Path(root).rglob("*.csv")):
        table = names.get(path.name)
        if table is None or (path.name in ("episodes.csv", "steps.csv") and not path.parent.name.startswith("test")):
            continue
        if "nominal" in pd.read_csv(path, nrows=0).columns:
            continue
        done.append(write_table(read_table(path, TABLES[table]), path, TABLES[table]))
    return done


def _main(argv: Sequence[str] | None = None) -> None:
    """``python -m risjam.experiments.gather --add-nominal DIR``: the nominal column for the test tables under DIR."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m risjam.experiments.gather", description=_main.__doc__)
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
