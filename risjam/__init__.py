"""risjam: RIS-assisted anti-jamming UAV path planning with DDPG/TD3 — a tested reproduction."""

__version__ = "0.1.0"


def evaluate(policy, N=20, label="my-policy", out=None, **kwargs):
    """Score any policy on the paper's test protocol and write a run directory (``plot --run``, ``compare`` read it).

    ``risjam.evaluate(policy, N=20, label="my-sac", out="runs/my-sac")``; see
    :func:`risjam.experiments.byo.evaluate` for the policy forms and the other arguments."""
    from risjam.experiments.byo import evaluate as _evaluate

    return _evaluate(policy, N=N, label=label, out=out, **kwargs)


def _register_env() -> None:
    try:
        from risjam.sim.env import register
    except ImportError:  # gymnasium missing: the batch API still works
        return
    register()


_register_env()
