"""`reproduce-all`: train the six systems of Fig 4 (and TD3 N=20 with 1-bit phases), plan Baseline 3, fly the three
reference flights, test all of them with the same protocol, gather tidy CSVs, run the beyond-the-paper experiments,
render Figs 4-15, summarise.

Each table is stored once: the train and test tables stay in their run directories (``.csv.gz`` when large,
:func:`risjam.storage.schema.write_table`), and ``<out>/gathered.json`` lists the runs and tests gathered, from which readers
(figures, claims, findings, compare) gather them on the fly (:func:`risjam.storage.gather.gathered_tables`).

Each system is one sweep job writing its own run directory ``<out>/runs/<algo>-N<n>/``; the job is complete iff its
test directory holds ``DONE``, so a re-run after an interruption (or from a committed ``results/``) only does what is
missing.  An existing test with other settings (e.g. a user's own ``risjam test``) is never replaced: the protocol's
test then goes into ``test-<settings>/`` (:func:`risjam.storage.gather.test_target`), and gathering picks the test
with the protocol's settings.  A run trained with another profile than the one asked for is a one-line error before
any work (:func:`check_profiles`), never a silent skip.  The references (``straight``, ``straight-cophase``,
``straight-dinkelbach``, :mod:`risjam.systems.references`) need no training: their job writes ``config.json`` and
runs the test protocol (seconds).  The planner (``baseline3-N20``) plans each duration of the protocol with the
profile's planner settings (:data:`PLANNER_SETTINGS`: a token plan in ``smoke``), then flies the same protocol.
``td3-N20-b1`` is TD3 N=20 trained with ``phase_bits = 1`` on the profile's shortened schedule
(``Profile.short_episodes``); its rows carry ``algo = td3-b1`` (``risjam.storage.schema.system_name``).

Beyond the paper (:func:`beyond_step`): after the systems are tested, the four experiments of
``risjam.protocol.beyond`` run on the gathered complete runs, with sizes by profile (:func:`beyond_settings`),
each writing ``beyond_*.csv`` and ``beyond_*.json`` at the top of ``out``.  The JSON records under ``inputs`` the
settings and a fingerprint of every input run (config without provenance, policy bytes); a table whose record
matches is not recomputed, one whose record differs (or is missing) is; validity's, made with the same settings,
is extended (only the cases of new runs are flown).

More seeds of a system, trained into a run directory below ``runs/`` and listed by ``risjam results add-seeds``,
are gathered right after that system's run with its protocol's test (:func:`gathered_runs`), so every verdict has
their seeds.  Of the beyond experiments only validity flies them (:data:`ALL_SEEDS_BEYOND`).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import pandas as pd

from risjam.errors import RisjamError
from risjam.storage.gather import GatheredRun, ProtocolSettings, gather, is_run_dir, pick_test, tables, test_target
from risjam.storage.gather import RUN_TABLES, write_index
from risjam.storage.gather import landmarks as scenario_landmarks
from risjam.profiles import Profile
from risjam.storage.rundir import DONE, mark_complete, read_config
from risjam.storage.schema import LANDMARKS, has_table, write_table

# (algo, N) of Fig 4 (a)-(f); Baseline 1 has no RIS.
TRAINED_SYSTEMS: tuple[tuple[str, int], ...] = (
    ("td3", 20), ("td3", 40), ("baseline2", 20), ("ddpg", 20), ("ddpg", 40), ("baseline1", 20),
)
# The non-learning reference flights (straight to q_F, θ = 0 / co-phased / Dinkelbach), on the N = 20 RIS.
REFERENCE_SYSTEMS: tuple[tuple[str, int], ...] = (("straight", 20), ("straight-cophase", 20), ("straight-dinkelbach", 20))
# The model-based planner (Baseline 3).
PLANNED_SYSTEMS: tuple[tuple[str, int], ...] = (("baseline3", 20),)
# Jammer positions (x, y) for the robustness extension (Fig 11), besides the trained one; chosen around the BS at
# distances 30-85 m, none used in training.
ROBUSTNESS_JAMMERS: tuple[tuple[float, float], ...] = ((-60.0, -60.0), (10.0, -40.0), (-40.0, 10.0))


def run_name(algo: str, n: int) -> str:
    return f"{algo}-N{0 if algo == 'baseline1' else n}"


@dataclass(frozen=True)
class System:
    """One system of reproduce-all: run directory name, algorithm, RIS size, its own scenario overrides, and whether
    it trains on the profile's shortened schedule (``Profile.short_episodes``)."""

    name: str
    algo: str
    n: int
    overrides: tuple[tuple[str, Any], ...] = ()
    short: bool = False

    @classmethod
    def of(cls, algo: str, n: int) -> "System":
        return cls(run_name(algo, n), algo, n)

    def scenario_overrides(self, base: dict[str, Any]) -> dict[str, Any]:
        return {**base, **dict(self.overrides)}

    def profile(self, profile: Profile) -> Profile:
        """The profile this system is trained with (the shortened schedule for ``short`` systems)."""
        if not self.short:
            return profile
        return profile.replace(episodes=min(profile.short_episodes or profile.episodes, profile.episodes))


#: TD3 N=20 trained with 1-bit phases (issue "beyond the paper", item 2), on the shortened schedule
TD3_B1 = System("td3-N20-b1", "td3", 20, (("phase_bits", 1),), short=True)
#: Everything reproduce-all runs by default (and the names its --systems option accepts), longest first
SYSTEMS: tuple[System, ...] = (*(System.of(a, n) for a, n in TRAINED_SYSTEMS), TD3_B1,
                               *(System.of(a, n) for a, n in PLANNED_SYSTEMS),
                               *(System.of(a, n) for a, n in REFERENCE_SYSTEMS))
#: planner settings (``risjam.systems.planner.PlannerConfig`` overrides) per profile name; others: the defaults.
#: smoke: one draw, one start, five L-BFGS-B iterations, no Dinkelbach scoring: a token plan, seconds per T
PLANNER_SETTINGS: dict[str, dict[str, str]] = {
    "smoke": {"draws": "1", "starts": "straight", "max_iter": "5", "rounds": "1", "evaluate_dinkelbach": "false"},
    "quick": {"draws": "4", "max_iter": "100", "rounds": "4"},
}


def planner_settings(profile: Profile) -> dict[str, Any]:
    """The planner's settings for ``profile`` (:data:`PLANNER_SETTINGS`), as recorded in its config.json."""
    from risjam.systems.planner import planner_config

    return planner_config(PLANNER_SETTINGS.get(profile.name, {})).to_dict()


def system_by_name(name: str) -> System:
    """The system of :data:`SYSTEMS` named ``name`` (its run directory name); RisjamError otherwise."""
    from risjam.errors import did_you_mean

    for s in SYSTEMS:
        if s.name == name:
            return s
    names = [s.name for s in SYSTEMS]
    raise RisjamError(f"unknown system {name!r}{did_you_mean(name, names)}; choose from {', '.join(names)}")


def protocol(algo: str, profile: Profile, scenario) -> ProtocolSettings:
    """The test protocol's settings for one system: the profile's durations, test and trajectory episodes; the
    nominal jammer, plus :data:`ROBUSTNESS_JAMMERS` for TD3 and DDPG."""
    jammers = [tuple(scenario.q_jammer[:2])]
    if algo in ("td3", "ddpg"):
        jammers += list(ROBUSTNESS_JAMMERS)
    return ProtocolSettings.of(profile.durations_s, profile.test_episodes, jammers, profile.trajectory_episodes)


def _profile(profile: dict) -> Profile:
    return Profile(**{**profile, "seeds": tuple(profile["seeds"]), "durations_s": tuple(profile["durations_s"])})


def system_job(algo: str, n: int, profile: dict, scenario_overrides: dict, runs_dir: str,
               test_name: str = "test", name: str | None = None, planner: dict | None = None) -> str:
    """Train (resuming whatever exists) and test one system into ``<run>/<test_name>``; a top-level function so
    worker processes can run it.  A test already there with the protocol's settings is kept (only marked complete).

    A reference flight has nothing to train: its run directory is created and tested with the same protocol (same
    durations, test episodes and fading keys) as the trained systems; the planner plans every duration of the
    protocol with ``planner`` settings first.
    """
    from risjam.systems.planner import planner_config
    from risjam.systems.registry import PLANNED, REFERENCES
    from risjam.protocol.evaluate import evaluate
    from risjam.systems.untrained import planner_run_dir, reference_run
    from risjam.systems.training import train
    from risjam.scenario import load_scenario

    prof = _profile(profile)
    scenario = load_scenario({**scenario_overrides, "N": n})
    name = name or run_name(algo, n)
    if algo in REFERENCES:
        run = reference_run(algo, scenario, Path(runs_dir), name=name)
    elif algo in PLANNED:
        run = planner_run_dir(scenario, Path(runs_dir), prof.durations_s, planner_config(planner or {}), name=name)
    else:
        run = train(algo, scenario, prof, Path(runs_dir), resume=True, progress=False, run_name=name)
    settings = protocol(algo, prof, scenario)
    test_dir = run / test_name
    if pick_test(run, settings) != test_dir:
        evaluate(run, settings.durations_s, settings.episodes, list(settings.jammers), settings.trajectory_episodes,
                 test_dir)
    mark_complete(test_dir)
    return str(run)


#: profile fields that shape the training (the others only shape the test, which gets its own directory)
TRAINING_FIELDS = ("name", "episodes", "seeds", "checkpoint_every", "warmup_steps")


def _describe(profile: dict) -> str:
    return f"{profile['name']}, {profile['episodes']} episodes, seeds {','.join(map(str, profile['seeds']))}"


def check_profiles(runs_dir: Path, systems: Sequence[System], profile: Profile) -> None:
    """Raise one RisjamError naming every existing run of ``systems`` that was trained with another profile (the
    planner: planned with other settings than the profile's)."""
    bad = []
    for system in systems:
        path = Path(runs_dir) / system.name
        if not is_run_dir(path):
            continue
        config = read_config(path)
        if system.algo == "baseline3":
            if config.get("planner") not in (None, planner_settings(profile)):
                bad.append(f"{path} was planned with other planner settings than profile {profile.name}'s")
            continue
        had = config.get("profile")
        if had is None:  # a reference run: nothing trained
            continue
        want = json.loads(json.dumps(system.profile(profile).to_dict()))
        if any(had.get(k) != want[k] for k in TRAINING_FIELDS):
            bad.append(f"{path} was trained with profile {_describe(had)}, not the asked-for {_describe(want)}")
    if bad:
        raise RisjamError(f"{'; '.join(bad)}: ask for its profile, or write to another --out")


def gathered_runs(runs_dir: Path, profile: Profile, scenario_overrides: dict,
                  notice: Callable[[str], None] | None = None) -> list[GatheredRun]:
    """The runs to gather: every system of :data:`SYSTEMS` whose test with this protocol is complete, each followed
    by the runs that ``gathered.json`` lists as more seeds of it (``risjam results add-seeds``; with their test of
    the system's protocol), then any other run directory under ``runs_dir`` with its default test, in that order.

    A run that adds seeds is recognised as :func:`risjam.storage.gather.add_seeds` accepted it: listed in the index,
    with the config of a system's run but provenance and seeds; so a second invocation writes the same index.  One
    with the config of a system's run that is not listed (or lacks the protocol's test) is left out, with a
    ``notice``: gathered with another test, or unchecked, its seeds would join that system's verdicts."""
    from risjam.scenario import load_scenario
    from risjam.storage.gather import listed_runs, system_key

    runs_dir = Path(runs_dir)
    managed = {s.name: s for s in SYSTEMS}

    def settings(name: str) -> ProtocolSettings:
        s = managed[name]
        return protocol(s.algo, profile, load_scenario({**s.scenario_overrides(scenario_overrides), "N": s.n}))

    def settings_for(run: GatheredRun) -> ProtocolSettings | None:
        if run.path.parent != runs_dir or run.path.name not in managed:
            return None
        return settings(run.path.name)

    def complete(r: GatheredRun) -> bool:
        return r.test_dir is not None and (r.test_dir / DONE).is_file()

    runs = gather([runs_dir], settings_for) if runs_dir.is_dir() else []
    top = {r.path for r in runs if r.path.parent == runs_dir and r.path.name in managed}
    own = [r for r in runs if r.path in top and complete(r)]
    listed = {p.resolve(): i for i, p in enumerate(listed_runs(runs_dir.parent))}
    order = {name: i for i, name in enumerate(managed)}
    rank = {r.path: (order[r.path.name], 0, 0, "") for r in own}  # sort key: system, own run first, index position
    own_keys = [(r, system_key(r.config)) for r in own]
    added, left_out = [], set()
    for run in sorted((r for r in runs if r.path not in top), key=lambda r: listed.get(r.path.resolve(), -1)):
        key = system_key(run.config)
        system = next((r for r, k in own_keys if k == key), None)  # the system it adds seeds to, if any
        if system is None:
            continue
        test = pick_test(run.path, settings(system.path.name), complete_only=True)
        if test is None or run.path.resolve() not in listed:
            left_out.add(run.path)
            if notice:
                notice(f"note: {run.path} not gathered: more seeds of {system.path.name}, " +
                       ("not listed (risjam results add-seeds)" if test is not None else "without its protocol's test"))
            continue
        added.append(GatheredRun(run.path, run.config, test))
        rank[run.path] = (order[system.path.name], 1, listed[run.path.resolve()], "")
    others = [r for r in runs if r.path not in top and r.path not in rank and r.path not in left_out
              and (r.path.name not in managed or complete(r))]
    return sorted([*own, *added, *others], key=lambda r: rank.get(r.path, (len(order), 0, 0, str(r.path))))

# ------------------------------------------------------------------------------------------------ beyond the paper
#: the beyond-the-paper experiments, in the order they run (``risjam.protocol.experiments.EXPERIMENTS``)
BEYOND: tuple[str, ...] = ("csi", "phase-bits", "jammer-motion", "ris-size", "validity")
#: grids per profile name (keyword arguments of the experiment functions); others: the functions' full grids
BEYOND_GRIDS: dict[str, dict[str, dict[str, Any]]] = {
    "smoke": {"csi": {"nmse_db": [-30.0, 0.0], "delays": [0, 5]}, "phase-bits": {"bits": [0, 1, 2]},
              "jammer-motion": {}, "ris-size": {"shapes": [[5, 4], [5, 8]]}},
    "quick": {"csi": {"nmse_db": [-30.0, -20.0, -10.0, 0.0], "delays": [0, 2, 5, 10, 20]}},
    # paper: the full grids at the protocol's 500 episodes, except RIS size (N up to 200: Baseline 2's Dinkelbach
    # solves at N = 200 dominate), which flies 200 test episodes per setting.  Measured on one core: CSI 15 settings
    # x 200 episodes x 5 seeds took 342 s (batched over all episodes), RIS size at 200 episodes 1492 s.
    "paper": {"ris-size": {"episodes": 200}},
}
_BEYOND_TABLE = {"csi": "beyond_csi", "phase-bits": "beyond_phase_bits", "jammer-motion": "beyond_jammer_motion",
                 "ris-size": "beyond_ris_size", "validity": "beyond_validity"}


def beyond_settings(profile: Profile) -> dict[str, dict[str, Any]]:
    """Keyword arguments of each beyond experiment for ``profile``: the profile's test episodes per setting, T = 30 s
    (or the protocol's largest T without 30 s), and :data:`BEYOND_GRIDS`; the validity experiment also flies all
    bounds at every duration of the protocol (so each claim can be re-decided under them)."""
    t = 30.0 if 30.0 in profile.durations_s else max(profile.durations_s)
    grids = BEYOND_GRIDS.get(profile.name, {})
    per_name = {"validity": {"grid_durations": [float(d) for d in profile.durations_s]}}
    return {name: {"episodes": int(profile.test_episodes), "duration_s": float(t), **per_name.get(name, {}),
                   **grids.get(name, {})} for name in BEYOND}


#: the beyond experiments that also fly the runs adding seeds to a system (``risjam results add-seeds``): validity,
#: whose ``validity_claims.csv`` decides the claims again and so needs their seeds.  The others fly each system's
#: first run (seeds 0-4 in ``results/``): descriptive sweeps whose grids are costly (CSI and RIS size took 1520 s and
#: 1492 s on one core for those runs, most of it Baseline 2's Dinkelbach solves).
ALL_SEEDS_BEYOND: tuple[str, ...] = ("validity",)


def beyond_inputs(name: str, runs: Sequence[GatheredRun]) -> list:
    """The complete runs (``beyond.Run``s) experiment ``name`` reads, of the gathered ``runs``: what its table
    depends on (reproduce-all and ``risjam beyond`` on a results directory use the same)."""
    return _beyond_inputs(name, *_complete_runs(runs))


def _complete_runs(runs: Sequence[GatheredRun]) -> tuple[list, set[Path]]:
    """The complete runs of ``runs`` as ``beyond.Run``s, and the paths of those that add seeds to a system."""
    from risjam.protocol.beyond import find_runs as beyond_runs
    from risjam.storage.gather import more_seeds
    from risjam.storage.rundir import is_complete

    return beyond_runs([r.path for r in runs if is_complete(r.path)]), more_seeds(runs)


def _beyond_inputs(name: str, complete, extra: set[Path]) -> list:
    runs = complete if name in ALL_SEEDS_BEYOND else [r for r in complete if r.path not in extra]
    if name == "csi":
        return [r for r in runs if r.algo == "baseline2"]
    if name == "phase-bits":
        return [r for r in runs if r.n_elements > 0]
    if name == "ris-size":
        return [r for r in runs if r.algo in ("baseline2", "td3")]
    return list(runs)


def _digest(path: Path) -> str | None:
    return hashlib.sha1(path.read_bytes()).hexdigest() if path.is_file() else None


def _fingerprint(run, out: Path) -> dict[str, Any]:
    """A run's identity for the beyond record: its path under ``out``, its config without provenance, its policy."""
    config = {k: v for k, v in read_config(run.path).items() if k not in ("risjam_version", "git_commit")}
    try:
        where = str(run.path.resolve().relative_to(out.resolve()))
    except ValueError:
        where = str(run.path)
    return {"run": where, "config": hashlib.sha1(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest(),
            "policy": _digest(run.path / "policy.pt")}


def beyond_record(name: str, settings: dict[str, Any], runs, out: Path) -> dict[str, Any]:
    """What a beyond table is made from (stored under ``inputs`` in its JSON): experiment, settings, input runs."""
    return json.loads(json.dumps({"experiment": name, "settings": settings,
                                  "runs": [_fingerprint(r, out) for r in runs]}, default=list))


def beyond_up_to_date(out: Path, name: str, record: dict[str, Any]) -> bool:
    """Whether ``out/beyond_<name>.csv`` exists and its JSON records exactly ``record`` as its inputs."""
    table = _BEYOND_TABLE[name]
    try:
        had = json.loads((Path(out) / f"{table}.json").read_text()).get("inputs")
    except (OSError, ValueError, AttributeError):
        return False
    return has_table(Path(out) / f"{table}.csv") and had == record


def beyond_job(name: str, runs: list[str], out: str, settings: dict[str, Any], inputs: dict[str, Any],
               marker: str) -> str:
    """One beyond experiment on the run directories ``runs``, writing into ``out``; then ``marker``/DONE (top-level:
    worker processes run it)."""
    import torch

    from risjam.protocol.experiments import EXPERIMENTS

    torch.set_num_threads(1)
    kwargs = dict(settings)
    if "shapes" in kwargs:
        kwargs["shapes"] = [tuple(s) for s in kwargs["shapes"]]
    if name == "validity":  # a table made with these settings keeps its rows: only the new runs' cases are flown
        from risjam.protocol.validity import extendable

        kwargs["extend"] = extendable(Path(out), **kwargs)
    path = EXPERIMENTS[name]([Path(r) for r in runs], out, inputs=inputs, **kwargs)
    mark_complete(Path(marker))
    return str(path)


def beyond_jobs(runs: Sequence[GatheredRun], out: Path, profile: Profile, echo: Callable[[str], None],
                experiments: Sequence[str] = BEYOND) -> list:
    """Jobs for the beyond ``experiments`` whose table is not up to date (the others are reported as skipped); an
    experiment without the runs it needs (e.g. no Baseline 2 for csi) is left out with a notice."""
    import shutil

    from risjam.orchestration.executors import Job

    jobs = []
    complete, extra = _complete_runs(runs)  # read once for every experiment
    for name, settings in beyond_settings(profile).items():
        if name not in experiments:
            continue
        used = _beyond_inputs(name, complete, extra)
        if not used and name != "ris-size":
            echo(f"beyond {name}: not run (no input run among the gathered ones)")
            continue
        record = beyond_record(name, settings, used, out)
        if beyond_up_to_date(out, name, record):
            echo(f"beyond {name}: {_BEYOND_TABLE[name]}.csv up to date, skipped")
            continue
        marker = out / ".beyond" / name
        shutil.rmtree(marker, ignore_errors=True)  # a marker of an earlier, different record
        jobs.append(Job(name=f"beyond-{name}", fn=beyond_job,
                        kwargs={"name": name, "runs": [str(r.path) for r in used], "out": str(out),
                                "settings": settings, "inputs": record, "marker": str(marker)},
                        run_dir=marker))
    return jobs


def summary(out: Path) -> pd.DataFrame:
    """Per system: episode of maximum (seed-mean) training reward (systems without training: empty), and test
    rate / distance / goal reached at the nominal jammer and T = 30 s (or the largest T tested)."""
    from risjam.stats.measures import measure

    tables = measure(out)
    per_t = tables["per_duration"]
    t_ref = 30.0 if (per_t.duration_s == 30.0).any() else per_t.duration_s.max()
    at_t = per_t[per_t.duration_s == t_ref].set_index("system")
    training = tables["training"].set_index("system")
    nan = float("nan")
    rows = []
    for system in [*training.index, *[s for s in at_t.index if s not in training.index]]:
        r = training.loc[system] if system in training.index else None
        t = at_t.loc[system] if system in at_t.index else None
        rows.append({"system": system, "episodes": int(r.episodes) if r is not None else 0,
                     "max_reward_episode": int(r.max_reward_episode) if r is not None else 0,
                     "max_reward": float(r.max_reward) if r is not None else nan,
                     f"rate_T{t_ref:g}": float(t.mean_rate) if t is not None else nan,
                     f"distance_T{t_ref:g}": float(t.final_distance) if t is not None else nan,
                     f"reached_T{t_ref:g}": float(t.reached) if t is not None else nan})
    return pd.DataFrame(rows)


def reproduce_all(profile: Profile, out: str | Path, executor: str = "local", address: str | None = None,
                  max_workers: int | None = None, scenario_overrides: dict[str, Any] | None = None,
                  echo: Callable[[str], None] = print, systems: Sequence[System | tuple[str, int]] = SYSTEMS,
                  beyond: bool = True, experiments: Sequence[str] = BEYOND) -> pd.DataFrame:
    """Run the reproduction of ``systems`` (default :data:`SYSTEMS`) into ``out``; returns the summary table (also
    printed).  Then, with ``beyond``, the beyond-the-paper ``experiments`` (default all of :data:`BEYOND`) on the
    gathered runs (:func:`beyond_jobs`).

    Figures and the summary cover every run gathered from ``out/runs`` (:func:`gathered_runs`), not only those run
    now; a figure lacking its inputs is skipped with a notice.
    """
    from risjam.orchestration.executors import Job, run_sweep
    from risjam.orchestration.plot import render
    from risjam.scenario import load_scenario

    out = Path(out)
    systems = tuple(s if isinstance(s, System) else System.of(*s) for s in systems)  # (algo, n) pairs allowed
    overrides = dict(scenario_overrides or {})
    runs_dir = out / "runs"
    check_profiles(runs_dir, systems, profile)
    jobs = []
    for system in systems:
        sc_over = system.scenario_overrides(overrides)
        run = runs_dir / system.name
        test_dir = test_target(run, protocol(system.algo, profile, load_scenario({**sc_over, "N": system.n})))
        kwargs = {"algo": system.algo, "n": system.n, "profile": system.profile(profile).to_dict(),
                  "scenario_overrides": sc_over, "runs_dir": str(runs_dir), "test_name": test_dir.name,
                  "name": system.name}
        if system.algo == "baseline3":
            kwargs["planner"] = planner_settings(profile)
        jobs.append(Job(name=system.name, fn=system_job, kwargs=kwargs, run_dir=test_dir))
    start = time.monotonic()
    done = [0]
    total = [len(jobs)]

    def on_event(kind: str, name: str, detail: Any = None) -> None:
        if kind in ("completed", "skipped", "failed"):
            done[0] += 1
        suffix = f": {detail}" if detail else ""
        echo(f"[{done[0]}/{total[0]} {time.monotonic() - start:7.1f}s] {name} {kind}{suffix}")

    echo(f"reproduce-all: profile {profile.name}, {len(jobs)} systems, seeds {list(profile.seeds)}, -> {out}")
    report = run_sweep(jobs, executor=executor, max_workers=max_workers, address=address, on_event=on_event)
    runs = gathered_runs(runs_dir, profile, overrides, notice=echo)
    kept = {r.path for r in runs}
    for system in SYSTEMS:
        path = runs_dir / system.name
        if is_run_dir(path) and path not in kept and system not in systems:
            echo(f"note: {path} not gathered: it has no complete test with profile {profile.name}'s protocol")
    marks = tables(runs, echo, names=())["landmarks"] if runs else scenario_landmarks(load_scenario(overrides))
    write_table(marks, out / "landmarks.csv", LANDMARKS)
    write_index(out, runs)  # the train / test tables stay in the runs, gathered from this list when read
    for name in RUN_TABLES:  # a gathered copy of an older version: a stale duplicate now
        for stale in (out / f"{name}.csv", out / f"{name}.csv.gz"):
            stale.unlink(missing_ok=True)
    failed = dict(report.failed)
    if beyond:
        extra = beyond_jobs(runs, out, profile, echo, experiments)
        if extra:
            done[0], total[0] = 0, len(extra)
            failed.update(run_sweep(extra, executor=executor, max_workers=max_workers, address=address,
                                    on_event=on_event).failed)
    render(out, out / "figures", "all", notice=echo)
    from risjam.stats.report import REPORT_BEGIN
    from risjam.stats.report import write as write_claims

    report = out / "REPORT.md"  # a report with a generated section (the committed one) gets its tables renewed
    has_section = report.is_file() and REPORT_BEGIN in report.read_text(encoding="utf-8")
    write_claims(out, report=report if has_section else None)  # verdict CSVs, claims.md: from the CSVs
    table = summary(out)
    echo(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    echo(f"reproduce-all finished in {time.monotonic() - start:.1f} s: figures in {out / 'figures'}, verdicts in "
         f"{out / 'claims.md'}; next: risjam compare --run YOUR_RUN --results {out}")
    if failed:
        raise RisjamError("failed: " + "; ".join(f"{k}: {v}" for k, v in failed.items()))
    return table
