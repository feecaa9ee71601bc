"""Where each system earns its rate, against every node: the per-slot test trajectories measured against the BS, the
jammer, the RIS and the ground (issue #31, item 3).

A model is only as good as the places where a flight earns its rate: the paper's d^-κ path loss from its 1 m
reference, flown at ground level, pays most near a node (the committed Baseline 3 earns about half of its rate
within 10 m of the BS), where 3GPP TR 38.901's path-loss models do not hold (d_2D >= 10 m) and the RIS's far field
has not begun.  For each (system, seed, mission duration T) of a ``test_steps`` table and each node X this gives the
closest approach min ||q_t - q_X|| and the share of the summed rate R_U^t earned in slots within 2 / 5 / 10 / 20 m of
q_X (:data:`PROXIMITY_RADII_M`, a slot exactly on a radius counts as within).  The node ``ground`` measures the
altitude z_t above z = 0 (the plane the BS and the jammer stand on): its closest approach is the minimum altitude.

* :func:`node_proximity_of`: pure, a ``test_steps`` frame and the node positions in, schema ``NODE_PROXIMITY`` out.
* :func:`node_proximity`: the same for a results directory (the gathered test trajectories at the nominal jammer,
  nodes from its ``landmarks.csv``); ``python -m risjam.stats.proximity RESULTS`` writes
  ``RESULTS/node_proximity.csv``.
* ``risjam.stats.findings.ris_proximity`` (table ``ris_proximity``) is the ``ris`` rows of this table.

The jammer distance of a row uses the row's own jammer position (``jammer_x``, ``jammer_y``; z from the node given),
so the robustness rows (another jammer position) are measured against their own jammer when ``nominal_only`` is off.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError

#: radii (m) of the shares: the deep-null zone next to the RIS (2-5 m), 38.901's 10 m (and N = 20's far-field
#: distance 8.2 m at ~755 MHz) and N = 40's far-field distance (17.7 m, inside 20 m)
PROXIMITY_RADII_M = (2, 5, 10, 20)
#: the nodes measured, in the table's order; ``ground`` is the altitude (distance to the plane z = 0)
NODES = ("bs", "jammer", "ris", "ground")
KEY = ["algo", "n_elements", "seed", "duration_s"]
OUT_NAME = "node_proximity.csv"


def _distances(df: pd.DataFrame, node: str, where: Sequence[float] | None) -> np.ndarray:
    x, y, z = (df[c].to_numpy(float) for c in ("x", "y", "z"))
    if node == "ground":
        return z.copy()
    q = np.asarray(where, dtype=np.float64).reshape(3)
    if node == "jammer" and "jammer_x" in df.columns and "jammer_y" in df.columns:
        qx, qy = df["jammer_x"].to_numpy(float), df["jammer_y"].to_numpy(float)
    else:
        qx, qy = q[0], q[1]
    return np.sqrt((x - qx) ** 2 + (y - qy) ** 2 + (z - q[2]) ** 2)


def node_proximity_of(steps: pd.DataFrame, nodes: Mapping[str, Sequence[float] | None],
                      nominal_only: bool = True) -> pd.DataFrame:
    """Per (algo, n_elements, seed, duration_s) of a ``test_steps`` table and per node of ``nodes`` (name -> [x, y,
    z]; ``ground`` needs no position): closest approach, rate shares within :data:`PROXIMITY_RADII_M`, slot counts
    and the mean rate (schema ``NODE_PROXIMITY``, module docstring).

    ``nominal_only``: only rows flown against the scenario's jammer (the robustness positions are other missions).
    Pure: reads no files; a system with zero summed rate gets shares 0 (the table admits no NaN).  Rows are sorted by
    the key, the nodes in the order given.
    """
    need = KEY + ["episode", "x", "y", "z", "rate"]
    missing = [c for c in need + (["nominal"] if nominal_only else []) if c not in steps.columns]
    if missing:
        raise RisjamError(f"test_steps table lacks columns {missing}")
    for name, where in nodes.items():
        if name != "ground" and (where is None or np.asarray(where, dtype=float).size != 3):
            raise RisjamError(f"node {name!r}: give its position as [x, y, z]")
    df = steps[steps["nominal"].astype(bool)] if nominal_only else steps
    rate = df["rate"].to_numpy(float)
    base = pd.DataFrame({"algo": df["algo"].astype(str).to_numpy(), "n_elements": df["n_elements"].to_numpy(np.int64),
                         "seed": df["seed"].to_numpy(np.int64), "duration_s": df["duration_s"].to_numpy(float),
                         "episode": df["episode"].to_numpy(np.int64), "rate": rate})
    frames = []
    for order, (name, where) in enumerate(nodes.items()):
        work = base.copy()
        work["dist"] = _distances(df, name, where)
        for r in PROXIMITY_RADII_M:
            work[f"near_{r}"] = np.where(work["dist"] <= r, rate, 0.0)
        work["in_10"] = (work["dist"] <= 10).astype(np.int64)
        g = work.groupby(KEY, sort=True)
        out = g.agg(episodes=("episode", "nunique"), slots=("rate", "size"), closest_m=("dist", "min"),
                    total=("rate", "sum"), slots_10m=("in_10", "sum"), mean_rate=("rate", "mean"),
                    **{f"near_{r}": (f"near_{r}", "sum") for r in PROXIMITY_RADII_M}).reset_index()
        total = out.pop("total").to_numpy(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            for r in PROXIMITY_RADII_M:
                out[f"share_{r}m"] = np.where(total != 0, out.pop(f"near_{r}").to_numpy(float) / total, 0.0)
        out["node"], out["_order"] = name, order
        frames.append(out)
    cols = [*KEY, "node", "episodes", "slots", "closest_m", *(f"share_{r}m" for r in PROXIMITY_RADII_M), "slots_10m",
            "mean_rate"]
    if not frames:
        return pd.DataFrame(columns=cols)
    out = pd.concat(frames, ignore_index=True).sort_values([*KEY, "_order"], kind="stable").reset_index(drop=True)
    for c in ("episodes", "slots", "slots_10m"):
        out[c] = out[c].astype(np.int64)
    return out[cols]


def landmark_nodes(results: str | Path) -> dict[str, list[float] | None] | None:
    """The nodes of :data:`NODES` from a results directory's ``landmarks.csv`` (ground needs no position); None
    without the file."""
    from risjam.storage.schema import LANDMARKS, has_table, read_table

    path = Path(results) / "landmarks.csv"
    if not has_table(path):
        return None
    marks = read_table(path, LANDMARKS).set_index("name")
    absent = [n for n in NODES if n != "ground" and n not in marks.index]
    if absent:
        raise RisjamError(f"{path}: no landmark {absent[0]!r}")
    return {n: (None if n == "ground" else marks.loc[n, ["x", "y", "z"]].to_numpy(float).tolist()) for n in NODES}


def node_proximity(results: str | Path) -> pd.DataFrame | None:
    """:func:`node_proximity_of` of a results directory's gathered per-slot test trajectories at the nominal jammer,
    the nodes from its ``landmarks.csv``; None without either table."""
    from risjam.storage.gather import gathered_table

    nodes = landmark_nodes(results)
    if nodes is None:
        return None
    steps = gathered_table(results, "test_steps")
    if steps is None:
        return None
    return node_proximity_of(steps, nodes)


def write_node_proximity(results: str | Path, out: str | Path | None = None) -> Path:
    """Write :func:`node_proximity` of ``results`` to ``out`` (default ``results/node_proximity.csv``; atomic)."""
    from risjam.storage.schema import NODE_PROXIMITY, write_table

    table = node_proximity(results)
    if table is None:
        raise RisjamError(f"{results}: no landmarks.csv or no test_steps to measure")
    return write_table(table, Path(out) if out is not None else Path(results) / OUT_NAME, NODE_PROXIMITY)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m risjam.stats.proximity [RESULTS [OUT]]``: write the every-node proximity table (default
    ``results`` -> ``results/node_proximity.csv``); a bad input is one line on stderr and exit 2."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) > 2 or any(a.startswith("-") for a in args):
        print("usage: python -m risjam.stats.proximity [RESULTS [OUT]]", file=sys.stderr)
        return 2
    try:
        path = write_node_proximity(args[0] if args else "results", args[1] if len(args) > 1 else None)
    except RisjamError as exc:
        print(f"risjam: error: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
