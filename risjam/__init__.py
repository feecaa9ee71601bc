"""risjam: RIS-assisted anti-jamming UAV path planning with DDPG/TD3 — a tested reproduction.

The package's rooms, from the bottom up (imports point down only; ``tests/test_layering.py``): ``errors``, the
settings ``scenario`` and ``profiles``, ``storage`` (run directories, the tables' schema, gathering), ``sim`` (the
batch simulator and its Gymnasium env), ``systems`` (learned, planned, references), ``protocol`` (the test protocol
and the test-time experiments), ``stats`` (verdicts, findings, the REPORT), ``figures``, ``orchestration``
(reproduce-all, sweeps, executors) and ``cli``.  :func:`evaluate` scores a user's own policy.
"""

from risjam.version import __version__

__all__ = ["__version__", "evaluate"]


def evaluate(policy, N=20, label="my-policy", out=None, **kwargs):
    """Score any policy on the paper's test protocol and write a run directory (``plot --run``, ``compare`` read it).

    ``risjam.evaluate(policy, N=20, label="my-sac", out="runs/my-sac")``; see
    :func:`risjam.protocol.byo.evaluate` for the policy forms and the other arguments."""
    from risjam.protocol.byo import evaluate as _evaluate

    return _evaluate(policy, N=N, label=label, out=out, **kwargs)


def _register_env() -> None:
    try:
        from risjam.sim.env import register
    except ImportError:  # gymnasium missing: the batch API still works
        return
    register()


def _install_old_paths() -> None:
    from risjam.compat import install

    install()


_register_env()
_install_old_paths()
