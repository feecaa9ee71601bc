"""The `risjam` command line: parse, validate, call one function per command, print.  No logic of its own."""

from __future__ import annotations

import functools
import math
import shlex
import sys
from pathlib import Path
from typing import Annotated, Callable, List, Optional, Sequence, TypeVar

import typer

from risjam.storage.atomic import ensure_writable_dir
from risjam.errors import RisjamError, did_you_mean
from risjam.profiles import DEFAULT_PROFILE

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="RIS-assisted anti-jamming UAV path planning with DDPG/TD3: train, test, baselines, figures.")
scenario_app = typer.Typer(no_args_is_help=True, help="Inspect the scenario (physics parameters).")
app.add_typer(scenario_app, name="scenario")


def _print_version(value: bool) -> None:
    if value:
        import risjam

        typer.echo(f"risjam {risjam.__version__}")
        raise typer.Exit()


@app.callback()
def _app_options(version: Annotated[bool, typer.Option("--version", callback=_print_version, is_eager=True,
                                                       help="Print the version and exit.")] = False) -> None:
    pass

SET_HELP = "Scenario override key=value (repeatable), e.g. --set p_jam_dbm=20 --set zeta=0.5."
HP_HELP = "Hyperparameter override key=value (repeatable), e.g. --hp critic_lr=1e-4."
PROFILE_HELP = f"Schedule: smoke (seconds), quick (minutes) or paper (the paper's, hours). Default: {DEFAULT_PROFILE}."

# Options shared by several commands, defined once (the defaults sit in each signature).
SetOpt = Annotated[Optional[List[str]], typer.Option("--set", help=SET_HELP)]
HpOpt = Annotated[Optional[List[str]], typer.Option("--hp", help=HP_HELP)]
ProfileOpt = Annotated[str, typer.Option("--profile", help=PROFILE_HELP, show_default=False)]
EpisodesOpt = Annotated[Optional[int], typer.Option("--episodes", help="Training episodes per seed "
                                                                        "(default: the profile's).")]
SeedsOpt = Annotated[Optional[str], typer.Option("--seeds", help="Seeds and ranges, e.g. 0,1,2 or 0-9, trained side "
                                                                 "by side as one ensemble (default: the profile's).")]
TrainWorkersOpt = Annotated[int, typer.Option("--workers", help="Processes to split the seeds over, one stack of "
                                              "seeds and one thread each, into one run directory (per seed the same "
                                              "numbers as one stack).")]
RunsOutOpt = Annotated[Path, typer.Option("--out", help="Parent directory of the run directory <algo>-N<n>.")]
ResumeOpt = Annotated[bool, typer.Option("--resume", help="Continue an interrupted run from its last checkpoint "
                                                          "(a complete run is left as it is).")]
ScenarioFileOpt = Annotated[Optional[Path], typer.Option("--scenario", help="A (partial) scenario TOML, or the name "
                                                          "of a shipped preset (paper, bounded, validated), applied "
                                                          "over the shipped defaults and before --set.")]
ExecutorOpt = Annotated[str, typer.Option("--executor", help="local (a process pool) | ray (a Ray cluster).")]
AddressOpt = Annotated[Optional[str], typer.Option("--address", help="Ray cluster address (or RAY_ADDRESS).")]
WorkersOpt = Annotated[Optional[int], typer.Option("--workers", help="Local worker processes (default: cores).")]
LabelOpt = Annotated[Optional[str], typer.Option("--label", help="Name of this system in the tables and legends "
                                                 "(default: the algorithm), so that two runs of one algorithm can be "
                                                 "compared; the run directory becomes <label>-N<n>.")]

T = TypeVar("T")


def user_errors(fn: Callable) -> Callable:
    """Print a RisjamError as one line on stderr and exit 2; other exceptions are bugs and keep their traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except RisjamError as exc:
            typer.echo(f"risjam: error: {exc}", err=True)
            raise typer.Exit(2) from None

    return wrapper


# ------------------------------------------------------------------------------------------------ parsing values
def _values(text: str, option: str, parse: Callable[[str], T], noun: str) -> list[T]:
    """The comma-separated values of ``option``; an empty item, or one ``parse`` rejects, is a RisjamError naming it."""
    items = [s.strip() for s in text.split(",")]
    if not text.strip() or any(not s for s in items):
        raise RisjamError(f"{option} {text}: an empty item; expected comma-separated values, each {noun}")
    out = []
    for item in items:
        try:
            out.append(parse(item))
        except ValueError:
            raise RisjamError(f"{option} {text}: {item} is not {noun}") from None
    return out


def _one_of(choices: Sequence[str], text: str) -> str:
    if text not in choices:
        raise ValueError(text)
    return text


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


def _positive(text: str) -> float:
    value = _finite(text)
    if value <= 0:
        raise ValueError(text)
    return value


def _integer(text: str) -> int:
    value = _finite(text)
    if value != int(value):
        raise ValueError(text)
    return int(value)


def _natural(text: str) -> int:
    value = _integer(text)
    if value < 0:
        raise ValueError(text)
    return value


def _durations(text: str) -> list[float]:
    return _values(text, "--durations", _positive, "a positive duration")


def _positive_count(value: Optional[int], option: str, noun: str) -> None:
    if value is not None and value <= 0:
        raise RisjamError(f"{option} {value}: {value} is not a positive number of {noun}")


def _seed_range(text: str) -> list[int]:
    """A seed ``7`` or an inclusive range ``0-9``."""
    first, sep, last = text.partition("-")
    if not sep:
        return [_natural(text)]
    lo, hi = _natural(first), _natural(last)
    if hi < lo:
        raise ValueError(text)
    return list(range(lo, hi + 1))


def _seeds(text: Optional[str]) -> Optional[tuple[int, ...]]:
    if text is None:
        return None
    seeds = [s for r in _values(text, "--seeds", _seed_range, "a seed (an integer >= 0) or a range a-b") for s in r]
    twice = next((s for i, s in enumerate(seeds) if s in seeds[:i]), None)
    if twice is not None:
        raise RisjamError(f"--seeds {text}: {twice} is given twice")
    return tuple(seeds)


def _kv(items: Optional[List[str]], what: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items or []:
        if "=" not in item:
            raise RisjamError(f"{what} {item!r} is not of the form key=value")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _scenario(sets: Optional[List[str]], n: Optional[int], scenario_file: Optional[Path]):
    from risjam.scenario import load_scenario

    overrides = _kv(sets, "--set")
    if n is not None:
        overrides["N"] = str(n)
    return load_scenario(overrides, path=scenario_file)


def _profile(name: str, episodes: Optional[int], seeds: Optional[str]):
    from risjam.profiles import get_profile

    profile = get_profile(name)
    _positive_count(episodes, "--episodes", "episodes")
    if episodes is not None:
        profile = profile.replace(episodes=episodes)
    parsed = _seeds(seeds)
    return profile.replace(seeds=parsed) if parsed else profile


def _resume_command(ctx: typer.Context) -> str:
    """The command line that continues the current run: the options given on the command line, then --resume."""
    names, c = [], ctx
    while c.parent is not None:
        names.insert(0, c.info_name)
        c = c.parent
    words = ["risjam", *names]
    for param in ctx.command.params:
        source = ctx.get_parameter_source(param.name)
        if source is None or source.name != "COMMANDLINE" or param.name == "resume":
            continue
        value = ctx.params[param.name]
        if param.param_type_name == "argument":
            words.append(str(value))
        elif getattr(param, "is_flag", False):
            words.append(param.opts[0] if value else param.secondary_opts[0])
        else:
            for v in value if param.multiple else [value]:
                words += [param.opts[0], str(v)]
    return shlex.join([*words, "--resume"])


@scenario_app.command("show")
@user_errors
def scenario_show(
    set_: SetOpt = None,
    n: Annotated[Optional[int], typer.Option("--N", help="RIS elements (5 x N/5 URA).")] = None,
    scenario_file: ScenarioFileOpt = None,
) -> None:
    """Print the resolved scenario: every key with its value, and the derived linear quantities."""
    from risjam.scenario import as_table

    for key, value in as_table(_scenario(set_, n, scenario_file)):
        typer.echo(f"{key:28s}  {value}")


def _train(ctx: typer.Context, algo: str, n: int, profile: str, episodes, seeds, out: Path, set_, hp, resume: bool,
           scenario_file, label: Optional[str] = None, workers: int = 1) -> None:
    from risjam.systems.training import TrainingInterrupted, stop_on_signals, train

    sc, prof, hps = _scenario(set_, n, scenario_file), _profile(profile, episodes, seeds), _kv(hp, "--hp")
    run_name = None
    if label is not None:
        from risjam.protocol.byo import check_label

        check_label(label)
        run_name = f"{label}-N{0 if algo == 'baseline1' or not sc.ris else sc.n_elements}"
    try:
        with stop_on_signals() as stop:
            run = train(algo, sc, prof, out, hp_overrides=hps, resume=resume,
                        progress="bar" if sys.stdout.isatty() else "lines", stop=stop, run_name=run_name,
                        label=label, workers=workers)
    except TrainingInterrupted as exc:
        last = f"episode {exc.checkpoint}" if exc.checkpoint else "none yet (resuming starts at episode 1)"
        typer.echo(f"risjam: interrupted at episode {exc.episode} of {exc.total}; last checkpoint: {last}; "
                   f"continue with `{_resume_command(ctx)}`", err=True)
        raise typer.Exit(exc.exit_code) from None
    except KeyboardInterrupt:  # before the loop (imports, setup): no episode ran in this process
        typer.echo(f"risjam: interrupted before the first episode; run `{_resume_command(ctx)}` to start or continue",
                   err=True)
        raise typer.Exit(130) from None
    typer.echo(f"run complete: {run}")


@app.command("train")
@user_errors
def train_cmd(
    ctx: typer.Context,
    algo: Annotated[str, typer.Option("--algo", help="td3 | ddpg")] = "td3",
    n: Annotated[int, typer.Option("--N", help="RIS elements N (5 x N/5 URA; the paper uses 20 and 40).")] = 20,
    profile: ProfileOpt = DEFAULT_PROFILE,
    episodes: EpisodesOpt = None,
    seeds: SeedsOpt = None,
    out: RunsOutOpt = Path("runs"),
    set_: SetOpt = None,
    hp: HpOpt = None,
    resume: ResumeOpt = False,
    scenario_file: ScenarioFileOpt = None,
    label: LabelOpt = None,
    workers: TrainWorkersOpt = 1,
) -> None:
    """Train DDPG or TD3 (phases + accelerations) on the shared simulator; writes a run directory.

    Ctrl-C (or SIGTERM) stops after the current episode with a checkpoint and prints the command that resumes."""
    if algo not in ("td3", "ddpg"):
        raise RisjamError(f"unknown --algo {algo!r}{did_you_mean(algo, ('td3', 'ddpg'))}: choose td3 or ddpg "
                          "(baselines: `risjam baseline`)")
    _positive_count(workers, "--workers", "workers")
    _train(ctx, algo, n, profile, episodes, seeds, out, set_, hp, resume, scenario_file, label, workers)


BASELINES = {"no-ris": "baseline1", "dinkelbach": "baseline2"}


@app.command("baseline")
@user_errors
def baseline_cmd(
    ctx: typer.Context,
    kind: Annotated[str, typer.Argument(help="no-ris (Baseline 1) | dinkelbach (Baseline 2) | planner (Baseline 3)")],
    n: Annotated[int, typer.Option("--N", help="RIS elements for Baselines 2, 3 (ignored by no-ris); planner: 0 "
                                   "plans without the RIS (ris=false, Baseline 1's physics).")] = 20,
    profile: ProfileOpt = DEFAULT_PROFILE,
    episodes: Annotated[Optional[int], typer.Option("--episodes", help="Training episodes per seed (default: the "
                                                    "profile's); planner: test episodes per T.")] = None,
    seeds: Annotated[Optional[str], typer.Option("--seeds", help="Seeds and ranges, e.g. 0,1,2 or 0-9, trained side "
                                                 "by side as one ensemble (default: the profile's; not the planner).")
                     ] = None,
    out: RunsOutOpt = Path("runs"),
    set_: SetOpt = None,
    hp: Annotated[Optional[List[str]], typer.Option("--hp", help=HP_HELP + " planner: its settings, e.g. "
                                                    "--hp draws=8.")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue an interrupted training run from its last "
                                         "checkpoint (the planner always reuses the plans it has).")] = False,
    scenario_file: ScenarioFileOpt = None,
    durations: Annotated[Optional[str], typer.Option("--durations", help="planner: mission durations T, s "
                                                     "(default: the profile's).")] = None,
    label: Annotated[Optional[str], typer.Option("--label", help="Name of this system in the tables and legends "
                                                 "(default: baseline1 / baseline2 / baseline3), e.g. a planner with "
                                                 "other --hp; the run directory becomes <label>-N<n>.")] = None,
    workers: TrainWorkersOpt = 1,
) -> None:
    """Train a baseline: TD3 on accelerations only, without RIS (no-ris) or with per-slot Dinkelbach phases; or plan
    the flight with the model known (planner: --hp sets planner settings, then the test protocol runs)."""
    if kind == "planner":
        from risjam.systems.planner import planner_config
        from risjam.protocol.byo import check_label
        from risjam.protocol.evaluate import planner_run

        if label is not None:
            check_label(label)
        _positive_count(episodes, "--episodes", "test episodes")
        prof, sc = _profile(profile, None, None), _scenario(set_, n or None, scenario_file)
        sc = sc if n else sc.replace(ris=False)  # --N 0: the optimal flight without the RIS
        cfg, durations_s = planner_config(_kv(hp, "--hp")), _durations(durations) if durations is not None else None
        ensure_writable_dir(out)
        run_dir = planner_run(sc, out, durations_s or prof.durations_s, episodes or prof.test_episodes, cfg,
                              prof.trajectory_episodes, log=typer.echo, label=label)
        typer.echo(f"run complete: {run_dir}")
        return
    if kind not in BASELINES:
        raise RisjamError(f"unknown baseline {kind!r}{did_you_mean(kind, [*BASELINES, 'planner'])}: choose one of "
                          f"{', '.join(BASELINES)}, planner")
    _positive_count(workers, "--workers", "workers")
    _train(ctx, BASELINES[kind], n, profile, episodes, seeds, out, set_, hp, resume, scenario_file, label, workers)


@app.command("test")
@user_errors
def test_cmd(
    run: Annotated[Optional[Path], typer.Option("--run", help="A trained run directory (or --policy / --sb3).")
                   ] = None,
    durations: Annotated[str, typer.Option("--durations", help="Mission durations T, s.")] = "5,10,15,20,25,30,35,40",
    episodes: Annotated[int, typer.Option("--episodes", help="Noise-free test episodes per duration.")] = 500,
    jammer: Annotated[Optional[List[str]], typer.Option("--jammer", help="Jammer x,y in m (repeatable); default: "
                                                        "the trained position.")] = None,
    trajectories: Annotated[int, typer.Option("--trajectories", help="Episodes per (seed, T) whose trajectory is "
                                              "written.")] = 3,
    out: Annotated[Optional[Path], typer.Option("--out", help="Output directory (default RUN/test; with --policy "
                                                "or --sb3: the new run directory, default runs/<label>-N<N>).")] = None,
    policy: Annotated[Optional[str], typer.Option("--policy", help="Your own policy, module:attr (a callable obs -> "
                                                  "action, an object with act/predict, or module:factory() to call "
                                                  "it); writes a new run directory.")] = None,
    sb3: Annotated[Optional[Path], typer.Option("--sb3", help="A Stable-Baselines3 model .zip (TD3, DDPG, SAC, PPO, "
                                                "A2C): its actor is rebuilt from the tensors of policy.pth and the "
                                                "zip's plain JSON, nothing unpickled.")] = None,
    sb3_algo: Annotated[Optional[str], typer.Option("--sb3-algo", help="Its algorithm, e.g. TD3, SAC (default: read "
                                                    "from the zip; must match it).")] = None,
    sb3_trust: Annotated[bool, typer.Option("--sb3-trust", help="Load the zip with Stable-Baselines3's own load, "
                                            "which unpickles it and runs any code it carries (needs the sb3 extra; "
                                            "only for files you trust).")] = False,
    n: Annotated[int, typer.Option("--N", help="--policy / --sb3: RIS elements N (5 x N/5 URA).")] = 20,
    set_: SetOpt = None,
    label: Annotated[Optional[str], typer.Option("--label", help="--policy / --sb3: its name in the tables and "
                                                 "legends (default: attr, or sb3-<zip stem>; _ becomes -).")] = None,
    learned: Annotated[bool, typer.Option("--learned/--scripted", help="--policy: a trained policy (its seed counts "
                                          "as one training draw) or a scripted one without training randomness.")
                       ] = True,
    replace: Annotated[bool, typer.Option("--replace", help="Replace the run's test (the one with these settings, "
                                          "else RUN/test) atomically; without it an existing test is never "
                                          "replaced: other settings go beside it into RUN/test-<settings>/.  With "
                                          "--policy / --sb3: re-score the policy run at --out in place, atomically.")
                       ] = False,
) -> None:
    """The paper's test protocol: 500 noise-free episodes per T, one batched rollout; writes tidy CSV and prints a
    per-T summary (mean rate, mean final distance, fraction 0-1 of the episodes that reached the goal).

    With --policy or --sb3, your own agent flies the same test episodes into a new run directory that plot --run,
    compare and gathering read like any other."""
    from risjam.protocol.evaluate import summary_text

    jammers = []
    for j in jammer or []:
        xy = _values(j, "--jammer", _finite, "a number")
        if len(xy) != 2:
            raise RisjamError(f"--jammer {j}: expected x,y (two numbers, m)")
        jammers.append((xy[0], xy[1]))
    durations_s = _durations(durations)
    _positive_count(episodes, "--episodes", "test episodes")
    if trajectories < 0:
        raise RisjamError(f"--trajectories {trajectories}: {trajectories} is not a number of episodes (>= 0)")
    if policy is not None or sb3 is not None:
        _test_own_policy(policy, sb3, sb3_algo, sb3_trust, run, n, set_, label, learned, out, durations_s,
                         episodes, jammers, trajectories, replace)
        return
    if sb3_algo is not None or sb3_trust:
        raise RisjamError("--sb3-algo / --sb3-trust go with --sb3 MODEL.zip")
    if run is None:
        raise RisjamError("test needs --run DIR (a trained run), --policy module:attr or --sb3 MODEL.zip")
    if out is not None or run.is_dir():  # the default RUN/test only inside an existing run dir
        ensure_writable_dir(out or run)
    from risjam.protocol.evaluate import run_test
    from risjam.storage.schema import table_file

    test_dir, done = run_test(run, durations_s, episodes, jammers or None, trajectories, out, replace=replace)
    if done == "kept":
        typer.echo(f"{test_dir} already holds this test (same settings): nothing to do (--replace runs it again)")
        return
    paths = [table_file(test_dir / "episodes.csv"), table_file(test_dir / "steps.csv")]
    typer.echo(f"{done} " + ", ".join(map(str, paths)))
    typer.echo(summary_text(paths[0]))


def _test_own_policy(policy: Optional[str], sb3: Optional[Path], sb3_algo: Optional[str], sb3_trust: bool,
                     run: Optional[Path], n: int, set_, label: Optional[str], learned: bool, out: Optional[Path],
                     durations_s: list[float], episodes: int, jammers: list, trajectories: int,
                     replace: bool) -> None:
    """``risjam test --policy`` / ``--sb3``: :func:`risjam.protocol.byo.evaluate` into a new run directory (or, with
    --replace, re-scored in place)."""
    from risjam.protocol.byo import check_label, evaluate as byo_evaluate, import_policy, load_sb3
    from risjam.protocol.evaluate import summary_text

    if policy is not None and sb3 is not None:
        raise RisjamError("give either --policy or --sb3, not both")
    if run is not None:
        raise RisjamError("--run tests a trained run; --policy / --sb3 write a new run directory (name it with --out; "
                          "--replace re-scores one in place)")
    if label is not None:
        check_label(label)  # an empty --label is an error, never the default
    if (sb3_algo is not None or sb3_trust) and sb3 is None:
        raise RisjamError("--sb3-algo / --sb3-trust go with --sb3 MODEL.zip, not --policy")
    warn = functools.partial(_warning)
    if policy is not None:
        agent, source = import_policy(policy), f"--policy {policy}"
        label = label or policy.removesuffix("()").rpartition(":")[2].rpartition(".")[2].replace("_", "-")
    else:
        agent, source = load_sb3(sb3, sb3_algo, trust=sb3_trust, warn=warn), f"--sb3 {sb3.name}"
        label = label or f"sb3-{sb3.stem}".replace("_", "-")
    path = byo_evaluate(agent, N=n, label=label, out=out, durations=durations_s, episodes=episodes,
                        sets=_kv(set_, "--set"), jammers=jammers or None, trajectories=trajectories,
                        learned=learned, source=source, replace=replace, warn=warn)
    typer.echo(f"{'re-scored' if replace else 'wrote'} {path}")
    typer.echo(summary_text(next(iter(sorted(path.glob("test/episodes.csv*"))))))
    typer.echo(f"next: risjam compare --run {path} --results results   |   risjam plot --run {path} --run results "
               f"--out {path}/figures")


def _warning(message: str) -> None:
    typer.echo(f"risjam: warning: {message}", err=True)


@app.command("compare")
@user_errors
def compare_cmd(
    run: Annotated[List[Path], typer.Option("--run", help="A run directory to judge (repeatable).")],
    results: Annotated[Path, typer.Option("--results", help="The systems to compare against: a results directory "
                                          "(the committed reproduction) or any directory of runs.")] = Path("results"),
    out: Annotated[Optional[Path], typer.Option("--out", help="Directory for compare.csv and compare.md (default: "
                                                "the first --run).")] = None,
    metric: Annotated[str, typer.Option("--metric", help="Metrics: mean_rate, final_distance, reached (a fraction "
                                        "0-1).")] = "mean_rate,final_distance,reached",
    durations: Annotated[Optional[str], typer.Option("--durations", help="Only these mission durations T, s "
                                                     "(default: every T both were tested at).")] = None,
) -> None:
    """Your runs against every committed system, per T: A - B, its 95 % CI over seeds then episodes, P(A better),
    and the REPORT's verdict (Better / Worse / Inconclusive); prints it and writes compare.csv and compare.md."""
    from risjam.stats.compare import DIRECTIONS, run_compare

    metrics = _values(metric, "--metric", functools.partial(_one_of, tuple(DIRECTIONS)),
                      f"one of {', '.join(DIRECTIONS)}")
    target = out if out is not None else run[0]
    ensure_writable_dir(target)
    run_compare(run, results, target, metrics, _durations(durations) if durations is not None else None,
                echo=typer.echo)


@app.command("plot")
@user_errors
def plot_cmd(
    fig: str = typer.Option("all", "--fig", help="Figures 4..16, comma-separated, or all; sensitivity for a sweep "
                            "dir."),
    results: Optional[Path] = typer.Option(
        None, "--results", help="A gathered results directory, a run directory or a directory of runs "
        "(default: results, unless --run is given)."),
    run: Optional[List[Path]] = typer.Option(
        None, "--run", help="A run directory, or a directory of runs (repeatable; the runs are plotted together)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output directory (default: SOURCE/figures for one "
                                       "source; required for several)."),
) -> None:
    """Render the paper's figures (and Figs 11-16) from tidy CSV alone: of a reproduction, or of your own runs.

    A figure whose inputs are missing (e.g. Fig 4 without train.csv) is skipped with a one-line notice; files whose
    bytes would not change are left alone."""
    from risjam.orchestration.plot import default_out, plot

    sources = ([results] if results is not None else []) + list(run or [])
    sources = sources or [Path("results")]
    figs = "all" if fig == "all" else tuple(f.strip() for f in fig.split(","))
    target = out if out is not None else default_out(sources)
    created = [p for p in (target, *target.parents) if not p.exists()]  # removed again if nothing is drawn
    if out is not None or all(Path(s).is_dir() for s in sources):  # the default SOURCE/figures only in a directory
        ensure_writable_dir(target)
    try:
        plot(sources, target, figs, echo=typer.echo)
    except RisjamError:
        for p in created:  # leaf first: only the empty directories this command made
            if p.is_dir() and not any(p.iterdir()):
                p.rmdir()
        raise


REPRODUCE_OUT = Path("risjam-runs")


@app.command("reproduce-all")
@user_errors
def reproduce_all_cmd(
    profile: ProfileOpt = DEFAULT_PROFILE,
    seeds: SeedsOpt = None,
    episodes: EpisodesOpt = None,
    out: Annotated[Path, typer.Option("--out", help="Results directory (runs/, CSVs, figures/); the committed "
                                      "reproduction only with an explicit --out results.")] = REPRODUCE_OUT,
    executor: str = typer.Option("local", "--executor", help="local | ray"),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster address (or RAY_ADDRESS)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local worker processes (default: cores)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help=SET_HELP),
    systems: Optional[str] = typer.Option(None, "--systems",
                                          help="Subset, e.g. td3-N20,baseline1-N0 (default: all)."),
    beyond: bool = typer.Option(True, "--beyond/--no-beyond",
                                help="Run the beyond-the-paper experiments (Figs 12-16) on the gathered runs."),
    experiments: Optional[str] = typer.Option(None, "--experiments",
                                              help="Beyond experiments to run, e.g. csi,ris-size (default: all of "
                                              "csi, phase-bits, jammer-motion, ris-size)."),
) -> None:
    """Train the six systems of Fig 4 and TD3 N=20 at 1-bit phases, plan Baseline 3, fly the references, test them
    all, run the beyond-the-paper experiments, plot Figs 4-16; skips completed work (re-run = resume).

    A run made with another profile than --profile is an error; an existing test of a run is never replaced (a
    test with other settings goes into its own test-<settings>/ directory)."""
    from risjam.orchestration.reproduce import BEYOND, SYSTEMS, reproduce_all, system_by_name

    chosen = SYSTEMS
    if systems:
        wanted = [s.strip() for s in systems.split(",") if s.strip()]
        if not wanted:
            raise RisjamError(f"--systems {systems!r}: no system named")
        chosen = tuple(system_by_name(w) for w in wanted)
    wanted_beyond = BEYOND if experiments is None else _values(
        experiments, "--experiments", functools.partial(_one_of, BEYOND), f"one of {', '.join(BEYOND)}")
    prof, overrides = _profile(profile, episodes, seeds), _kv(set_, "--set")
    ensure_writable_dir(out)
    reproduce_all(prof, out, executor=executor, address=address, max_workers=workers, scenario_overrides=overrides,
                  echo=typer.echo, systems=chosen, beyond=beyond, experiments=wanted_beyond)


@app.command("sweep")
@user_errors
def sweep_cmd(
    systems: Annotated[str, typer.Option("--systems", help="Systems, e.g. td3-N20,baseline1-N0.")],
    out: Annotated[Path, typer.Option("--out", help="Sweep directory (runs/, sweep.csv).")],
    grid: Annotated[Optional[List[str]], typer.Option("--grid", help="key=v1,v2,... (repeatable: product).")] = None,
    vary: Annotated[Optional[List[str]], typer.Option("--vary", help="key=v1,v2,... one key at a time around the "
                                                      "defaults (repeatable).")] = None,
    point: Annotated[Optional[List[str]], typer.Option("--point", help="An explicit point key=v,key=v, or 'paper' "
                                                       "(no key) (repeatable; joins the --vary points).")] = None,
    profile: ProfileOpt = DEFAULT_PROFILE,
    episodes: EpisodesOpt = None,
    seeds: SeedsOpt = None,
    test_episodes: Annotated[Optional[int], typer.Option("--test-episodes", help="Test episodes per (point, T) "
                                                         "(default: the profile's).")] = None,
    durations: Annotated[str, typer.Option("--durations", help="Test mission durations T, s.")] = "30",
    executor: ExecutorOpt = "local",
    address: AddressOpt = None,
    workers: WorkersOpt = None,
    set_: SetOpt = None,
    hp: HpOpt = None,
) -> None:
    """Grid sweep over scenario keys / hyperparameters x systems x seeds; resumable; writes OUT/sweep.csv."""
    from risjam.orchestration.sweep import parse_axes, parse_points, parse_systems, run_sweep_grid

    chosen = parse_systems(systems)
    axes_grid, axes_vary = parse_axes(grid, "--grid"), parse_axes(vary, "--vary")
    if not axes_grid and not axes_vary and not point:
        raise RisjamError("sweep needs at least one --grid or --vary key=v1,v2,... or --point key=v,key=v")
    prof = _profile(profile, episodes, seeds)
    _positive_count(test_episodes, "--test-episodes", "test episodes")
    _positive_count(workers, "--workers", "workers")
    if test_episodes is not None:
        prof = prof.replace(test_episodes=test_episodes)
    durations_s = _durations(durations)
    overrides, hps = _kv(set_, "--set"), _kv(hp, "--hp")
    explicit = parse_points(point, "--point", hps)
    from risjam.scenario import load_scenario

    load_scenario(overrides)
    ensure_writable_dir(out)
    run_sweep_grid(chosen, axes_grid, axes_vary, prof, out, durations_s=durations_s, scenario_overrides=overrides,
                   hp_overrides=hps, executor=executor, address=address, max_workers=workers, echo=typer.echo,
                   explicit_points=explicit)


beyond_app = typer.Typer(no_args_is_help=True,
                         help="Beyond the paper: test-time experiments on trained runs, one CSV each (Figs 12-16).")
app.add_typer(beyond_app, name="beyond")
ResultsOpt = Annotated[Path, typer.Option("--results", help="A results directory (its complete runs/*) or one run "
                                                            "directory.")]
RunOpt = Annotated[Optional[List[Path]], typer.Option("--run", help="A run directory (repeatable); replaces the runs "
                                                                    "of --results.")]
BeyondOutOpt = Annotated[Optional[Path], typer.Option("--out", help="Directory for the CSV (default: --results, "
                                                                    "but the committed reproduction only when named).")]
BeyondEpisodesOpt = Annotated[int, typer.Option("--episodes", help="Test episodes per setting.")]
DurationOpt = Annotated[float, typer.Option("--duration", help="Mission duration T, s.")]


def _beyond(name: str, results: Path, runs: Optional[List[Path]], out: Optional[Path], episodes: int,
            duration: float, **kw) -> None:
    from risjam.protocol.beyond import default_out
    from risjam.protocol.experiments import EXPERIMENTS

    _positive_count(episodes, "--episodes", "test episodes")
    if not duration > 0:
        raise RisjamError(f"--duration {duration:g}: {duration:g} is not a positive duration")
    if not runs and not results.is_dir():
        raise RisjamError(f"--results {results}: no such directory")
    source = list(runs) if runs else _beyond_source(name, results)
    target = default_out(results, out)
    ensure_writable_dir(target)
    typer.echo(f"wrote {EXPERIMENTS[name](source, target, episodes=episodes, duration_s=duration, **kw)}")


def _beyond_source(name: str, results: Path):
    """What ``risjam beyond NAME --results R`` flies: R's runs, or, where its index lists runs adding seeds to a
    system, the runs reproduce-all gives that experiment (:func:`risjam.orchestration.reproduce.beyond_inputs`)."""
    from risjam.orchestration.reproduce import beyond_inputs
    from risjam.storage.gather import INDEX, indexed_runs, more_seeds

    indexed = indexed_runs(results) if (results / INDEX).is_file() else None
    if not indexed or not more_seeds(indexed):
        return results
    return [r.path for r in beyond_inputs(name, indexed)] or results


@beyond_app.command("csi")
@user_errors
def beyond_csi_cmd(
    nmse_db: Annotated[str, typer.Option("--nmse-db", help="CSI NMSE values eps^2, dB.")] = "-30,-25,-20,-15,-10,-5,0",
    delays: Annotated[str, typer.Option("--delays", help="CSI delays k, slots (>= 0).")] = ",".join(map(str, range(21))),
    results: ResultsOpt = Path("results"),
    run: RunOpt = None,
    out: BeyondOutOpt = None,
    episodes: BeyondEpisodesOpt = 500,
    duration: DurationOpt = 30.0,
) -> None:
    """Fig 12: Baseline 2 with estimated (NMSE) or outdated (k slots) CSI; writes beyond_csi.csv."""
    levels = _values(nmse_db, "--nmse-db", _finite, "an NMSE in dB (a finite number)") if nmse_db.strip() else []
    ks = _values(delays, "--delays", _natural, "a delay in slots (an integer >= 0)") if delays.strip() else []
    _beyond("csi", results, run, out, episodes, duration, nmse_db=levels, delays=ks)


@beyond_app.command("phase-bits")
@user_errors
def beyond_phase_bits_cmd(
    bits: Annotated[str, typer.Option("--bits", help="Phase resolutions b, bits (0 = continuous).")] = "0,1,2,3",
    results: ResultsOpt = Path("results"),
    run: RunOpt = None,
    out: BeyondOutOpt = None,
    episodes: BeyondEpisodesOpt = 500,
    duration: DurationOpt = 30.0,
) -> None:
    """Fig 13: every RIS system tested with b-bit phase shifters; writes beyond_phase_bits.csv."""
    from risjam.scenario import load_scenario

    values = _values(bits, "--bits", _natural, "a number of bits (an integer >= 0)")
    for b in values:
        load_scenario(phase_bits=b)  # one-line error naming phase_bits before any rollout
    _beyond("phase-bits", results, run, out, episodes, duration, bits=values)


@beyond_app.command("jammer-motion")
@user_errors
def beyond_jammer_motion_cmd(
    motions: Annotated[str, typer.Option("--motions", help="Jammer motion models: static, gauss_markov, patrol.")
                       ] = "static,gauss_markov,patrol",
    speed: Annotated[Optional[float], typer.Option("--speed", help="jammer_speed_mps (default: the run's "
                                                   "scenario).")] = None,
    memory: Annotated[Optional[float], typer.Option("--memory", help="jammer_memory alpha per second, [0, 1].")
                      ] = None,
    radius: Annotated[Optional[float], typer.Option("--radius", help="jammer_patrol_radius_m.")] = None,
    results: ResultsOpt = Path("results"),
    run: RunOpt = None,
    out: BeyondOutOpt = None,
    episodes: BeyondEpisodesOpt = 500,
    duration: DurationOpt = 30.0,
) -> None:
    """Fig 14: every system against a moving jammer; writes beyond_jammer_motion.csv."""
    from risjam.scenario import load_scenario

    names = _values(motions, "--motions", str, "a motion model")
    params = {k: v for k, v in (("jammer_speed_mps", speed), ("jammer_memory", memory),
                                ("jammer_patrol_radius_m", radius)) if v is not None}
    for m in names:
        load_scenario(jammer_motion=m, **params)  # one-line error naming the key before any rollout
    _beyond("jammer-motion", results, run, out, episodes, duration, motions=names, speed_mps=speed, memory=memory,
            patrol_radius_m=radius)


def _shape(text: str) -> tuple[int, int]:
    nx, ny = (int(p) for p in text.lower().split("x"))
    return nx, ny


@beyond_app.command("ris-size")
@user_errors
def beyond_ris_size_cmd(
    shapes: Annotated[str, typer.Option("--shapes", help="RIS shapes N_x x N_y, comma-separated.")
                      ] = "5x4,5x8,10x10,10x20",
    references: Annotated[str, typer.Option("--references", help="Reference systems along the straight flight.")
                          ] = "straight,straight-cophase,straight-dinkelbach",
    results: ResultsOpt = Path("results"),
    run: RunOpt = None,
    out: BeyondOutOpt = None,
    episodes: BeyondEpisodesOpt = 500,
    duration: DurationOpt = 30.0,
) -> None:
    """Fig 15: the RIS size N along fixed flights (references, Baseline 2 replayed); writes beyond_ris_size.csv."""
    from risjam.scenario import load_scenario

    parsed = _values(shapes, "--shapes", _shape, "a shape N_x x N_y like 5x4")
    for nx, ny in parsed:
        load_scenario(n_x=nx, n_y=ny)  # one-line error naming n_x / n_y
    refs = _values(references, "--references", str, "a reference system") if references.strip() else []
    _beyond("ris-size", results, run, out, episodes, duration, shapes=parsed, references=refs)


@beyond_app.command("validity")
@user_errors
def beyond_validity_cmd(
    distance: Annotated[float, typer.Option("--distance", help="The R-U distance bound ris_min_distance_m, m.")] = 10.0,
    evm: Annotated[float, typer.Option("--evm", help="The transceiver EVM kappa (0.08 = 8 %).")] = 0.08,
    noise_dbm: Annotated[float, typer.Option("--noise-dbm", help="The noise power sigma^2, dBm.")] = -109.0,
    grid: Annotated[str, typer.Option("--grid-durations", help="Durations T (s) at which all bounds together are "
                                      "also flown, for the claims' systems.")] = "5,10,15,20,25,30,35,40",
    replan: Annotated[bool, typer.Option("--replan/--no-replan", help="Re-plan Baseline 3 under each model.")] = True,
    presets: Annotated[str, typer.Option("--presets", help="Shipped scenario presets flown as models of their own "
                                         "(comma-separated; '' for none).")] = "validated",
    extend: Annotated[bool, typer.Option("--extend", help="Keep the rows of an existing beyond_validity.csv made with "
                                         "these settings and fly only the cases it lacks (a new model, more seeds)."
                                         )] = False,
    results: ResultsOpt = Path("results"),
    run: RunOpt = None,
    out: BeyondOutOpt = None,
    episodes: BeyondEpisodesOpt = 500,
    duration: DurationOpt = 30.0,
) -> None:
    """Fig 16: every system re-tested under each physical bound of the model and all of them; writes
    beyond_validity.csv."""
    from risjam.scenario import load_scenario

    bounds = {"distance": {"ris_min_distance_m": distance}, "evm": {"evm": evm}, "noise": {"noise_dbm": noise_dbm}}
    for keys in bounds.values():
        load_scenario(**keys)  # one-line error naming the key before any rollout
    durations = _values(grid, "--grid-durations", _positive, "a positive duration") if grid.strip() else []
    named = _values(presets, "--presets", str, "a preset name") if presets.strip() else []
    for name in named:
        load_scenario(path=name)  # one-line error naming an unknown preset
    _beyond("validity", results, run, out, episodes, duration, bounds=bounds, grid_durations=durations,
            replan=replan, presets=named, extend=extend)


@app.command("reference-check")
@user_errors
def reference_check_cmd(
    task: Annotated[Optional[List[str]], typer.Option("--task", help="Gymnasium task (repeatable): Pendulum-v1, "
                                                      "InvertedPendulum-v5 (needs the reference extra).")] = None,
    steps: Annotated[Optional[int], typer.Option("--steps", help="Env steps per seed (default: the task's, "
                                                 "Pendulum-v1 20000, InvertedPendulum-v5 30000).")] = None,
    seeds: Annotated[str, typer.Option("--seeds", help="Seeds and ranges, e.g. 0-4.")] = "0-4",
    algos: Annotated[str, typer.Option("--algos", help="td3, ddpg or both.")] = "td3,ddpg",
    impls: Annotated[str, typer.Option("--impls", help="ours (risjam), sb3 (Stable-Baselines3) or both.")
                     ] = "ours,sb3",
    warmup: Annotated[Optional[int], typer.Option("--warmup", help="Uniform-random steps before the first update "
                                                  "(SB3's learning_starts; default 1000).")] = None,
    eval_every: Annotated[Optional[int], typer.Option("--eval-every", help="Env steps between evaluations "
                                                      "(default: the task's, 1000 / 2000).")] = None,
    eval_episodes: Annotated[Optional[int], typer.Option("--eval-episodes", help="Deterministic episodes per "
                                                         "evaluation (default: the task's, 5 / 3).")] = None,
    hp: HpOpt = None,
    out: Annotated[Path, typer.Option("--out", help="Directory of the run directories <impl>-<algo>-<task>/, the "
                                      "tables and figures/.")] = Path("risjam-reference"),
) -> None:
    """Our TD3 / DDPG beside Stable-Baselines3's with identical hyperparameters on Gymnasium tasks: learning curves
    over seeds, the final return with its Welch CI and ours - SB3 with its CI and p; complete runs are skipped."""
    from risjam.orchestration.reference import reference_check

    parsed = _seeds(seeds) or ()
    names = _values(algos, "--algos", str, "an algorithm")
    which = _values(impls, "--impls", str, "an implementation")
    ensure_writable_dir(out)
    reference_check(task or ["Pendulum-v1"], names, which, parsed, out, steps=steps, warmup=warmup,
                    eval_every=eval_every, eval_episodes=eval_episodes, hp=_kv(hp, "--hp"), echo=typer.echo)


results_app = typer.Typer(no_args_is_help=True, help="Maintain a results directory (the committed reproduction).")
app.add_typer(results_app, name="results")


@results_app.command("compact")
@user_errors
def results_compact_cmd(
    directory: Annotated[Path, typer.Argument(help="A results directory (e.g. results), converted in place.")],
) -> None:
    """Convert a results directory in place to the light layout, changing no number: every CSV over 32 KiB becomes
    .csv.gz (removed only after it reads back equal), and the gathered train / test tables at its top are removed
    once they equal what is gathered from its runs/ (listed in gathered.json)."""
    import time

    from risjam.storage.gather import compact

    start = time.monotonic()
    done = compact(directory, echo=typer.echo)
    typer.echo(f"compacted {directory}: {len(done.compressed)} compressed, {len(done.removed)} gathered duplicates "
               f"removed, {len(done.kept)} kept, in {time.monotonic() - start:.1f} s")


@results_app.command("add-seeds")
@user_errors
def results_add_seeds_cmd(
    directory: Annotated[Path, typer.Argument(help="A results directory with gathered.json (e.g. results).")],
    runs: Annotated[List[Path], typer.Argument(help="Tested run directories inside it that train more seeds of "
                                                    "systems it already has (e.g. results/runs/seeds5-9/td3-N20).")],
) -> None:
    """Add runs with more seeds of a committed system to DIRECTORY/gathered.json (same config but the seeds, same
    test settings, disjoint seeds: checked before anything is written); every table gathered from DIRECTORY then
    has those seeds."""
    from risjam.storage.gather import add_seeds

    path = add_seeds(directory, runs, echo=typer.echo)
    typer.echo(f"wrote {path}")


@results_app.command("diagnose-collapse")
@user_errors
def results_diagnose_collapse_cmd(
    directory: Annotated[Path, typer.Argument(help="A results directory with gathered.json (e.g. results), or a "
                                                   "sweep directory (every run beneath it).")],
) -> None:
    """Why learned seeds collapse: fly every learned run's final actors on the training mission and write
    DIRECTORY/collapse_diagnosis.csv (saturation, slots whose request the mobility model applies as zero, the bound
    held there, and how much exploration would move the UAV under each envelope_rule)."""
    import time

    from risjam.protocol.collapse import write_diagnosis

    start = time.monotonic()
    path = write_diagnosis(directory)
    typer.echo(f"wrote {path} in {time.monotonic() - start:.1f} s")


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
