"""Score the peer agent (``train_sb3_td3.py``'s models, one per seed) on risjam's test protocol and compare it.

    python examples/score_sb3.py --models runs/sb3-td3 --out results/peers/sb3-td3-N20 --results results

Flies the protocol's test episodes (every T, 500 episodes, the same keys as every committed system) through
``risjam.evaluate``, then writes ``compare.csv`` / ``compare.md`` against the committed systems (``risjam compare``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import risjam


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, required=True, help="folder of seed-<s>.zip")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--label", default="sb3-td3")
    a = ap.parse_args()
    from stable_baselines3 import TD3

    models = {int(p.stem.split("-")[1]): TD3.load(p, device="cpu") for p in sorted(a.models.glob("seed-*.zip"))}
    training = a.models / "training.json"
    desc = "Stable-Baselines3 TD3 on risjam/RisUav-v0 (the paper's state), examples/train_sb3_td3.py"
    if training.exists():
        desc += f"; training: {json.loads(training.read_text())}"
    t0 = time.perf_counter()
    risjam.evaluate(models, N=20, label=a.label, out=a.out, description=desc)
    print(f"scored {len(models)} seeds in {time.perf_counter() - t0:.0f} s -> {a.out}")


if __name__ == "__main__":
    main()
