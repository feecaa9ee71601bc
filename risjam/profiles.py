"""Profiles: the schedule of an experiment (how long, how many seeds, how big the test) - not physics, not hyperparameters.

``paper`` is the paper's schedule (Table II: 3000 episodes of 300 steps; 500 noise-free test episodes per mission
duration T = 5..40 s).  ``quick`` runs in minutes on a 2-core laptop and ``smoke`` in seconds, for CI; neither can show
convergence (a stock TD3 here needs ~600-1000 episodes), they exercise the whole pipeline.  ``paper`` trains five
seeds side by side (one ensemble): the paper reports one training run per system, but one seed is a random draw
(TD3 N=20 gave 1.30 / 4.01 / 0.95 bit/s/Hz at T = 30 s over three seeds), so seeds are the unit of evidence.
``short_episodes`` is the declared shortened schedule of the extra systems trained with another scenario (TD3 N=20
at 1-bit phases: half the paper's episodes, same seeds; smoke: the smoke schedule).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from risjam.errors import RisjamError, did_you_mean

DURATIONS_S: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)


@dataclass(frozen=True)
class Profile:
    name: str
    episodes: int  # training episodes per seed
    seeds: tuple[int, ...]  # training seeds (trained side by side as one ensemble)
    checkpoint_every: int  # episodes between checkpoints
    test_episodes: int  # noise-free test episodes per mission duration
    durations_s: tuple[float, ...]  # mission durations T of the test protocol
    trajectory_episodes: int  # test episodes per (seed, T) whose per-slot trajectory is written
    warmup_steps: int  # uniform-random actions before learning starts (per seed)
    #: training episodes of the systems on the declared shortened schedule (reproduce-all's td3-N20-b1); None: the
    #: full ``episodes`` (never more than ``episodes``)
    short_episodes: int | None = None

    def replace(self, **kw) -> "Profile":
        return replace(self, **kw)

    def to_dict(self) -> dict:
        return asdict(self)


PROFILES: dict[str, Profile] = {
    "smoke": Profile("smoke", episodes=3, seeds=(0,), checkpoint_every=2, test_episodes=8,
                     durations_s=(5.0, 30.0, 40.0), trajectory_episodes=1, warmup_steps=300),
    "quick": Profile("quick", episodes=150, seeds=(0, 1), checkpoint_every=25, test_episodes=100,
                     durations_s=DURATIONS_S, trajectory_episodes=2, warmup_steps=3000, short_episodes=75),
    "paper": Profile("paper", episodes=3000, seeds=(0, 1, 2, 3, 4), checkpoint_every=100, test_episodes=500,
                     durations_s=DURATIONS_S, trajectory_episodes=3, warmup_steps=3000, short_episodes=1500),
}


#: The profile of every command that trains when none is named: seconds, so trying a command never starts hours of
#: work by surprise; a real run names its profile.
DEFAULT_PROFILE = "smoke"


def get_profile(name: str) -> Profile:
    try:
        return PROFILES[name]
    except KeyError:
        raise RisjamError(f"unknown profile {name!r}{did_you_mean(name, PROFILES)}; "
                          f"choose one of {', '.join(PROFILES)}") from None
