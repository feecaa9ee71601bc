"""The `risjam` command line: parse, validate, call one function per command, print.  No logic of its own."""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Callable, List, Optional

import typer

from risjam.atomic import ensure_writable_dir
from risjam.errors import RisjamError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="RIS-assisted anti-jamming UAV path planning with DDPG/TD3: train, test, baselines, figures.")
scenario_app = typer.Typer(no_args_is_help=True, help="Inspect the scenario (physics parameters).")
app.add_typer(scenario_app, name="scenario")

SET_HELP = "Scenario override key=value (repeatable), e.g. --set p_jam_dbm=20 --set zeta=0.5."
HP_HELP = "Hyperparameter override key=value (repeatable), e.g. --hp critic_lr=1e-4."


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


def _seeds(text: Optional[str]) -> Optional[tuple[int, ...]]:
    if text is None:
        return None
    try:
        seeds = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise RisjamError(f"--seeds expects comma-separated integers, got {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise RisjamError(f"--seeds needs distinct integers, got {text!r}")
    return seeds


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise RisjamError(f"{what} expects comma-separated numbers, got {text!r}") from None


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
    from risjam.experiments.profiles import get_profile

    profile = get_profile(name)
    if episodes is not None:
        if episodes <= 0:
            raise RisjamError(f"--episodes must be positive, got {episodes}")
        profile = profile.replace(episodes=episodes)
    parsed = _seeds(seeds)
    return profile.replace(seeds=parsed) if parsed else profile


@scenario_app.command("show")
@user_errors
def scenario_show(
    set_: Optional[List[str]] = typer.Option(None, "--set", help=SET_HELP),
    n: Optional[int] = typer.Option(None, "--N", help="RIS elements (5 x N/5 URA)."),
    scenario_file: Optional[Path] = typer.Option(None, "--scenario", help="A (partial) scenario TOML."),
) -> None:
    """Print the resolved scenario: every key with its value, and the derived linear quantities."""
    from risjam.scenario import as_table

    for key, value in as_table(_scenario(set_, n, scenario_file)):
        typer.echo(f"{key:28s}  {value}")


def _train(algo: str, n: int, profile: str, episodes, seeds, out: Path, set_, hp, resume: bool, scenario_file) -> None:
    from risjam.experiments.train import train

    run = train(algo, _scenario(set_, n, scenario_file), _profile(profile, episodes, seeds), out,
                hp_overrides=_kv(hp, "--hp"), resume=resume, progress=sys.stderr.isatty())
    typer.echo(f"run complete: {run}")


@app.command("train")
@user_errors
def train_cmd(
    algo: str = typer.Option("td3", "--algo", help="td3 | ddpg"),
    n: int = typer.Option(20, "--N", help="RIS elements N (5 x N/5 URA; the paper uses 20 and 40)."),
    profile: str = typer.Option("quick", "--profile", help="smoke | quick | paper"),
    episodes: Optional[int] = typer.Option(None, "--episodes", help="Override the profile's episodes per seed."),
    seeds: Optional[str] = typer.Option(None, "--seeds", help="Comma-separated seeds, trained as one ensemble."),
    out: Path = typer.Option(Path("runs"), "--out", help="Parent directory of the run directory."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help=SET_HELP),
    hp: Optional[List[str]] = typer.Option(None, "--hp", help=HP_HELP),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run from its last checkpoint."),
    scenario_file: Optional[Path] = typer.Option(None, "--scenario", help="A (partial) scenario TOML."),
) -> None:
    """Train DDPG or TD3 (phases + accelerations) on the shared simulator; writes a run directory."""
    if algo not in ("td3", "ddpg"):
        raise RisjamError(f"unknown --algo {algo!r}: choose td3 or ddpg (baselines: `risjam baseline`)")
    _train(algo, n, profile, episodes, seeds, out, set_, hp, resume, scenario_file)


BASELINES = {"no-ris": "baseline1", "dinkelbach": "baseline2"}


@app.command("baseline")
@user_errors
def baseline_cmd(
    kind: str = typer.Argument(..., help="no-ris (Baseline 1) | dinkelbach (Baseline 2) | planner (Baseline 3)"),
    n: int = typer.Option(20, "--N", help="RIS elements for Baselines 2, 3 (ignored by no-ris)."),
    profile: str = typer.Option("quick", "--profile", help="smoke | quick | paper"),
    episodes: Optional[int] = typer.Option(None, "--episodes"),
    seeds: Optional[str] = typer.Option(None, "--seeds"),
    out: Path = typer.Option(Path("runs"), "--out"),
    set_: Optional[List[str]] = typer.Option(None, "--set", help=SET_HELP),
    hp: Optional[List[str]] = typer.Option(None, "--hp", help=HP_HELP),
    resume: bool = typer.Option(False, "--resume"),
    scenario_file: Optional[Path] = typer.Option(None, "--scenario"),
    durations: Optional[str] = typer.Option(None, "--durations",
                                            help="planner: mission durations T, s (default: the profile's)."),
) -> None:
    """Train a baseline: TD3 on accelerations only, without RIS (no-ris) or with per-slot Dinkelbach phases; or plan
    the flight with the model known (planner: --hp sets planner settings, then the test protocol runs)."""
    if kind == "planner":
        from risjam.baselines.planner import planner_config, run

        prof, sc = _profile(profile, None, None), _scenario(set_, n, scenario_file)
        cfg, durations_s = planner_config(_kv(hp, "--hp")), _floats(durations, "--durations") if durations else None
        ensure_writable_dir(out)
        run_dir = run(sc, out, durations_s or prof.durations_s, episodes or prof.test_episodes, cfg,
                      prof.trajectory_episodes, log=typer.echo)
        typer.echo(f"run complete: {run_dir}")
        return
    if kind not in BASELINES:
        raise RisjamError(f"unknown baseline {kind!r}: choose one of {', '.join(BASELINES)}, planner")
    _train(BASELINES[kind], n, profile, episodes, seeds, out, set_, hp, resume, scenario_file)


@app.command("test")
@user_errors
def test_cmd(
    run: Path = typer.Option(..., "--run", help="A trained run directory."),
    durations: str = typer.Option("5,10,15,20,25,30,35,40", "--durations", help="Mission durations T, s."),
    episodes: int = typer.Option(500, "--episodes", help="Noise-free test episodes per duration."),
    jammer: Optional[List[str]] = typer.Option(None, "--jammer", help="Jammer x,y (repeatable); default: trained."),
    trajectories: int = typer.Option(3, "--trajectories", help="Episodes per (seed, T) whose trajectory is written."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output directory (default RUN/test)."),
) -> None:
    """The paper's test protocol: 500 noise-free episodes per T, one batched rollout; writes tidy CSV."""
    from risjam.experiments.evaluate import evaluate

    jammers = []
    for j in jammer or []:
        xy = _floats(j, "--jammer")
        if len(xy) != 2:
            raise RisjamError(f"--jammer expects x,y, got {j!r}")
        jammers.append((xy[0], xy[1]))
    durations_s = _floats(durations, "--durations")
    if out is not None or run.is_dir():  # the default RUN/test only inside an existing run dir
        ensure_writable_dir(out or run / "test")
    paths = evaluate(run, durations_s, episodes, jammers or None, trajectories, out)
    typer.echo("wrote " + ", ".join(map(str, paths)))


@app.command("plot")
@user_errors
def plot_cmd(
    fig: str = typer.Option("all", "--fig", help="Figure 4..15, comma-separated, or all; sensitivity for a sweep dir."),
    results: Optional[Path] = typer.Option(
        None, "--results", help="A gathered results directory, a run directory or a directory of runs "
        "(default: results, unless --run is given)."),
    run: Optional[List[Path]] = typer.Option(
        None, "--run", help="A run directory, or a directory of runs (repeatable; the runs are plotted together)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output directory (default: SOURCE/figures for one "
                                       "source; required for several)."),
) -> None:
    """Render the paper's figures (and Figs 11-15) from tidy CSV alone: of a reproduction, or of your own runs.

    A figure whose inputs are missing (e.g. Fig 4 without train.csv) is skipped with a one-line notice; files whose
    bytes would not change are left alone."""
    from risjam.experiments.plot import default_out, plot

    sources = ([results] if results is not None else []) + list(run or [])
    sources = sources or [Path("results")]
    figs = "all" if fig == "all" else tuple(f.strip() for f in fig.split(","))
    target = out if out is not None else default_out(sources)
    if out is not None or all(Path(s).is_dir() for s in sources):  # the default SOURCE/figures only in a directory
        ensure_writable_dir(target)
    plot(sources, target, figs, echo=typer.echo)


REPRODUCE_OUT = Path("risjam-runs")


@app.command("reproduce-all")
@user_errors
def reproduce_all_cmd(
    profile: str = typer.Option("smoke", "--profile", help="smoke | quick | paper"),
    seeds: Optional[str] = typer.Option(None, "--seeds"),
    episodes: Optional[int] = typer.Option(None, "--episodes"),
    out: Path = typer.Option(REPRODUCE_OUT, "--out", help="Results directory (runs/, CSVs, figures/); the committed "
                             "reproduction only with an explicit --out results."),
    executor: str = typer.Option("local", "--executor", help="local | ray"),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster address (or RAY_ADDRESS)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local worker processes (default: cores)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help=SET_HELP),
    systems: Optional[str] = typer.Option(None, "--systems",
                                          help="Subset, e.g. td3-N20,baseline1-N0 (default: all six)."),
) -> None:
    """Train the six systems of Fig 4, test them, plot Figs 4-11; skips completed work (re-run = resume).

    A run made with another profile than --profile is an error; an existing test of a run is never replaced (a
    test with other settings goes into its own test-<settings>/ directory)."""
    from risjam.experiments.reproduce import SYSTEMS, reproduce_all, run_name

    chosen = SYSTEMS
    if systems:
        names = {run_name(a, n): (a, n) for a, n in SYSTEMS}
        wanted = [s.strip() for s in systems.split(",") if s.strip()]
        unknown = [w for w in wanted if w not in names]
        if unknown:
            raise RisjamError(f"unknown --systems {unknown}; choose from {', '.join(names)}")
        chosen = tuple(names[w] for w in wanted)
    prof, overrides = _profile(profile, episodes, seeds), _kv(set_, "--set")
    ensure_writable_dir(out)
    reproduce_all(prof, out, executor=executor, address=address, max_workers=workers, scenario_overrides=overrides,
                  echo=typer.echo, systems=chosen)


@app.command("sweep")
@user_errors
def sweep_cmd(
    systems: str = typer.Option(..., "--systems", help="Systems, e.g. td3-N20,baseline1-N0."),
    grid: Optional[List[str]] = typer.Option(None, "--grid", help="key=v1,v2,... (repeatable: product)."),
    vary: Optional[List[str]] = typer.Option(None, "--vary",
                                             help="key=v1,v2,... one key at a time around the defaults (repeatable)."),
    out: Path = typer.Option(..., "--out", help="Sweep directory (runs/, sweep.csv)."),
    profile: str = typer.Option("quick", "--profile", help="smoke | quick | paper"),
    episodes: Optional[int] = typer.Option(None, "--episodes"),
    seeds: Optional[str] = typer.Option(None, "--seeds"),
    test_episodes: Optional[int] = typer.Option(None, "--test-episodes", help="Test episodes per (point, T)."),
    durations: str = typer.Option("30", "--durations", help="Test mission durations T, s."),
    executor: str = typer.Option("local", "--executor", help="local | ray"),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster address (or RAY_ADDRESS)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local worker processes (default: cores)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help=SET_HELP),
    hp: Optional[List[str]] = typer.Option(None, "--hp", help=HP_HELP),
) -> None:
    """Grid sweep over scenario keys / hyperparameters x systems x seeds; resumable; writes OUT/sweep.csv."""
    from risjam.experiments.sweep import parse_axes, parse_systems, run_sweep_grid

    chosen = parse_systems(systems)
    axes_grid, axes_vary = parse_axes(grid, "--grid"), parse_axes(vary, "--vary")
    if not axes_grid and not axes_vary:
        raise RisjamError("sweep needs at least one --grid or --vary key=v1,v2,...")
    prof = _profile(profile, episodes, seeds)
    if test_episodes is not None:
        if test_episodes <= 0:
            raise RisjamError(f"--test-episodes must be positive, got {test_episodes}")
        prof = prof.replace(test_episodes=test_episodes)
    durations_s = _floats(durations, "--durations")
    overrides, hps = _kv(set_, "--set"), _kv(hp, "--hp")
    from risjam.scenario import load_scenario

    load_scenario(overrides)
    ensure_writable_dir(out)
    run_sweep_grid(chosen, axes_grid, axes_vary, prof, out, durations_s=durations_s, scenario_overrides=overrides,
                   hp_overrides=hps, executor=executor, address=address, max_workers=workers, echo=typer.echo)


beyond_app = typer.Typer(no_args_is_help=True,
                         help="Beyond the paper: test-time experiments on trained runs, one CSV each (Figs 12-15).")
app.add_typer(beyond_app, name="beyond")
RESULTS_HELP = "A results directory (its complete runs/*) or one run directory."
RUN_HELP = "A run directory (repeatable); replaces the runs of --results."
BEYOND_OUT_HELP = "Directory for the CSV (default: --results)."


def _ints(text: str, what: str) -> list[int]:
    try:
        values = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise RisjamError(f"{what} expects comma-separated integers, got {text!r}") from None
    if not values or any(v != int(v) for v in values):
        raise RisjamError(f"{what} expects comma-separated integers, got {text!r}")
    return [int(v) for v in values]


def _beyond(name: str, results: Path, runs: Optional[List[Path]], out: Optional[Path], episodes: int,
            duration: float, **kw) -> None:
    from risjam.experiments.beyond import EXPERIMENTS

    if episodes <= 0:
        raise RisjamError(f"--episodes must be positive, got {episodes}")
    if not duration > 0:
        raise RisjamError(f"--duration must be positive, got {duration}")
    if not runs and not results.is_dir():
        raise RisjamError(f"--results {results}: no such directory")
    source = list(runs) if runs else results
    target = out or results
    ensure_writable_dir(target)
    typer.echo(f"wrote {EXPERIMENTS[name](source, target, episodes=episodes, duration_s=duration, **kw)}")


@beyond_app.command("csi")
@user_errors
def beyond_csi_cmd(
    nmse_db: str = typer.Option("-30,-25,-20,-15,-10,-5,0", "--nmse-db", help="CSI NMSE values eps^2, dB."),
    delays: str = typer.Option(",".join(map(str, range(21))), "--delays", help="CSI delays k, slots (>= 0)."),
    results: Path = typer.Option(Path("results"), "--results", help=RESULTS_HELP),
    run: Optional[List[Path]] = typer.Option(None, "--run", help=RUN_HELP),
    out: Optional[Path] = typer.Option(None, "--out", help=BEYOND_OUT_HELP),
    episodes: int = typer.Option(500, "--episodes", help="Test episodes per setting."),
    duration: float = typer.Option(30.0, "--duration", help="Mission duration T, s."),
) -> None:
    """Fig 12: Baseline 2 with estimated (NMSE) or outdated (k slots) CSI; writes beyond_csi.csv."""
    import math

    levels = _floats(nmse_db, "--nmse-db") if nmse_db.strip() else []
    if not all(math.isfinite(x) for x in levels):
        raise RisjamError(f"--nmse-db: NMSE values must be finite numbers of dB, got {nmse_db!r}")
    ks = _ints(delays, "--delays") if delays.strip() else []
    if any(k < 0 for k in ks):
        raise RisjamError(f"--delays must be >= 0 slots, got {delays!r}")
    _beyond("csi", results, run, out, episodes, duration, nmse_db=levels, delays=ks)


@beyond_app.command("phase-bits")
@user_errors
def beyond_phase_bits_cmd(
    bits: str = typer.Option("0,1,2,3", "--bits", help="Phase resolutions b, bits (0 = continuous)."),
    results: Path = typer.Option(Path("results"), "--results", help=RESULTS_HELP),
    run: Optional[List[Path]] = typer.Option(None, "--run", help=RUN_HELP),
    out: Optional[Path] = typer.Option(None, "--out", help=BEYOND_OUT_HELP),
    episodes: int = typer.Option(500, "--episodes", help="Test episodes per setting."),
    duration: float = typer.Option(30.0, "--duration", help="Mission duration T, s."),
) -> None:
    """Fig 13: every RIS system tested with b-bit phase shifters; writes beyond_phase_bits.csv."""
    from risjam.scenario import load_scenario

    values = _ints(bits, "--bits")
    for b in values:
        load_scenario(phase_bits=b)  # one-line error naming phase_bits before any rollout
    _beyond("phase-bits", results, run, out, episodes, duration, bits=values)


@beyond_app.command("jammer-motion")
@user_errors
def beyond_jammer_motion_cmd(
    motions: str = typer.Option("static,gauss_markov,patrol", "--motions", help="Jammer motion models."),
    speed: Optional[float] = typer.Option(None, "--speed", help="jammer_speed_mps (default: the run's scenario)."),
    memory: Optional[float] = typer.Option(None, "--memory", help="jammer_memory alpha per second, [0, 1]."),
    radius: Optional[float] = typer.Option(None, "--radius", help="jammer_patrol_radius_m."),
    results: Path = typer.Option(Path("results"), "--results", help=RESULTS_HELP),
    run: Optional[List[Path]] = typer.Option(None, "--run", help=RUN_HELP),
    out: Optional[Path] = typer.Option(None, "--out", help=BEYOND_OUT_HELP),
    episodes: int = typer.Option(500, "--episodes", help="Test episodes per setting."),
    duration: float = typer.Option(30.0, "--duration", help="Mission duration T, s."),
) -> None:
    """Fig 14: every system against a moving jammer; writes beyond_jammer_motion.csv."""
    from risjam.scenario import load_scenario

    names = [m.strip() for m in motions.split(",") if m.strip()]
    if not names:
        raise RisjamError(f"--motions expects comma-separated motion models, got {motions!r}")
    params = {k: v for k, v in (("jammer_speed_mps", speed), ("jammer_memory", memory),
                                ("jammer_patrol_radius_m", radius)) if v is not None}
    for m in names:
        load_scenario(jammer_motion=m, **params)  # one-line error naming the key before any rollout
    _beyond("jammer-motion", results, run, out, episodes, duration, motions=names, speed_mps=speed, memory=memory,
            patrol_radius_m=radius)


@beyond_app.command("ris-size")
@user_errors
def beyond_ris_size_cmd(
    shapes: str = typer.Option("5x4,5x8,10x10,10x20", "--shapes", help="RIS shapes N_x x N_y, comma-separated."),
    references: str = typer.Option("straight,straight-cophase,straight-dinkelbach", "--references",
                                   help="Reference systems along the straight flight."),
    results: Path = typer.Option(Path("results"), "--results", help=RESULTS_HELP),
    run: Optional[List[Path]] = typer.Option(None, "--run", help=RUN_HELP),
    out: Optional[Path] = typer.Option(None, "--out", help=BEYOND_OUT_HELP),
    episodes: int = typer.Option(500, "--episodes", help="Test episodes per setting."),
    duration: float = typer.Option(30.0, "--duration", help="Mission duration T, s."),
) -> None:
    """Fig 15: the RIS size N along fixed flights (references, Baseline 2 replayed); writes beyond_ris_size.csv."""
    from risjam.scenario import load_scenario

    parsed = []
    for item in (s.strip() for s in shapes.split(",")):
        parts = item.lower().split("x")
        try:
            nx, ny = (int(p) for p in parts)
        except ValueError:
            raise RisjamError(f"--shapes expects N_x x N_y pairs like 5x4,10x10, got {item!r}") from None
        load_scenario(n_x=nx, n_y=ny)  # one-line error naming n_x / n_y
        parsed.append((nx, ny))
    refs = [r.strip() for r in references.split(",") if r.strip()]
    _beyond("ris-size", results, run, out, episodes, duration, shapes=parsed, references=refs)


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
