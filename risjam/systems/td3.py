"""TD3 / DDPG (Sec. IV-B, IV-C; Table II) as a stacked ensemble: S seeds trained side by side in one process.

One code path.  TD3 = clipped double-Q + target policy smoothing + delayed policy update; DDPG is the same code with
one critic, policy delay 1 and no target noise (as in Stable-Baselines3).  Every network of the ensemble is an MLP
whose layer weights are stacked ``(E, in, out)`` (E = S for actors, S * n_critics for critics: the twin critics are an
extra ensemble axis) and evaluated with ``torch.baddbmm``.  Forward and backward passes are written by hand (small
fixed ReLU nets, so the chain rule is three lines per layer; ``tests/test_agents.py`` checks them against autograd),
and each network keeps all its parameters, gradients and Adam moments in one flat contiguous buffer, so an Adam step
or a Polyak update is a handful of tensor ops whatever the number of layers or seeds.

Exactness of the ensemble: member ``s`` only ever reads its own slices (its weights, its replay storage, its random
numbers drawn from its own ``torch.Generator`` seeded with ``s``), each member's loss is summed (not averaged) over the
members and Adam is element-wise, so training S seeds together equals training each alone (tested to ~1e-6).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, Mapping, Sequence

import torch

from risjam.sim.batch import RewardOptions
from risjam.systems.replay import StackedReplay
from risjam.errors import RisjamError, did_you_mean


@dataclass(frozen=True)
class TD3Config:
    """TD3 hyperparameters (Table II and Sec. V "Experiment Settings").

    * ``critic_lr``: the text says 1e-3 for the critics, Table II lists one value 1e-4 for "actor and critic".  We take
      the text's 1e-3: it names the critic explicitly and separately from the actor's 1e-4, and it is the classic DDPG
      pair (Lillicrap et al. 2016: actor 1e-4, critic 1e-3).  Override with ``critic_lr=1e-4`` for the table's value.
    * Noise: the paper draws the additive noise from a "complex Gaussian distribution with zero mean and variance 0.2",
      but actions are real.  ``noise_model="real"`` (default) adds real N(0, var) per action coordinate, the standard
      TD3 reading; ``noise_model="complex"`` adds the real part of CN(0, var), i.e. N(0, var / 2).
    * Target policy smoothing: a' = clip(mu'(s') + clip(eps, -c, c), -1, 1), eps ~ N(0, target_noise_var), c =
      ``target_noise_clip`` = sigma_m^2 = 0.5 (Sec. IV-C).  Actions live in [-1, 1]^act_dim (the tanh output); the
      simulator maps them to phases pi*a and accelerations A_max*a.
    * ``policy_delay``: the actor and all target networks are updated on every ``policy_delay``-th critic update.

    Learner options beyond the paper (:data:`LEARNER_OPTIONS`; each off by default, so the paper's learner, its
    numbers and its ``config.json`` are unchanged; :meth:`to_dict` omits an option left at its default):

    * ``clock``: append the remaining mission time (T - t)/T to the state (obs_dim 7 -> 8; 1 at reset, 0 after the
      last slot; ``BatchSim(clock=True)`` computes it).  The paper's state has no time in it, so "arrive by T"
      (constraint (1b)) cannot be represented; Pardo et al., "Time Limits in Reinforcement Learning" (ICML 2018): when
      the limit is part of the task, the remaining time belongs in the state.
    * ``terminal`` (needs ``clock``): the end of the mission is a true terminal state: the critic target of the last
      slot is y = c r (no bootstrap), y = c r + gamma min_k Q'_k(s', a') before (Pardo et al.).  Without the clock the
      last slot would be indistinguishable from the others, so ``terminal`` alone is refused.
    * ``reward_scale`` c: the critic learns from c r_t (eq-reward) instead of r_t (rlkit's ``reward_scale``); per-slot
      rewards are ~1 and returns ~300, so Q ~ 1/(1 - gamma) ~ 100 with c = 1.
    * ``pre_activation_weight`` lambda: a penalty lambda (1/B) sum_i ||x_i||^2 on the actor's pre-tanh outputs x_i
      added to the actor loss, against tanh saturation (a saturated actor has zero gradient and stays saturated).
      The form is rlkit's DDPG/TD3 ``policy_pre_activation_weight`` (``(pre_tanh_value**2).sum(dim=1).mean()``);
      its gradient 2 lambda x_i / B joins dL/dx of the hand-written actor backward.
    * ``shaping`` (``"paper"`` | ``"potential"``): the distance term of eq-reward.  ``"potential"`` is
      zeta (d_{t-1} - gamma d_t) with this config's ``gamma``, potential-based shaping (Ng, Harada & Russell, ICML
      1999): it drops the hidden per-slot penalty zeta (1 - gamma) d_t of the paper's shaping and leaves the optimal
      policy unchanged (:class:`risjam.sim.batch.RewardOptions`).  A learner option, not a scenario key, because its
      gamma is the learner's discount (``--hp gamma=0.997`` moves both) and the test protocol does not read rewards.
    * ``terminal_penalty`` w (needs ``terminal``): the reward of the last slot gains -w d_{T_w}, so that (1b), q_F
      reached at T, is part of the return.  Only a terminal last slot with the clock in the state can carry it: a
      learner that cannot tell the last slot from the others would see it as noise on any slot.
    """

    gamma: float = 0.99
    tau: float = 5e-3
    batch_size: int = 128
    buffer_size: int = 100_000
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    actor_hidden: tuple[int, ...] = (64, 128, 64)
    critic_hidden: tuple[int, ...] = (64, 128)
    n_critics: int = 2
    policy_delay: int = 2
    exploration_noise_var: float = 0.2
    target_noise_var: float = 0.2
    target_noise_clip: float = 0.5
    noise_model: str = "real"  # "real" | "complex"
    adam_beta1: float = 0.9
    adam_beta2: float = 0.999
    adam_eps: float = 1e-8
    clock: bool = False
    terminal: bool = False
    reward_scale: float = 1.0
    pre_activation_weight: float = 0.0
    shaping: str = "paper"  # "paper" | "potential"
    terminal_penalty: float = 0.0

    def __post_init__(self) -> None:
        if self.terminal and not self.clock:
            raise RisjamError("hyperparameter terminal=true needs clock=true: without the remaining time in the state "
                              "the last slot looks like any other")
        if not math.isfinite(self.reward_scale) or self.reward_scale <= 0:
            raise RisjamError(f"hyperparameter reward_scale must be a positive number, got {self.reward_scale}")
        if not math.isfinite(self.pre_activation_weight) or self.pre_activation_weight < 0:
            raise RisjamError(f"hyperparameter pre_activation_weight must be >= 0, got {self.pre_activation_weight}")
        if self.noise_model not in ("real", "complex"):
            raise RisjamError(f"hyperparameter noise_model must be 'real' or 'complex', got {self.noise_model!r}")
        if self.n_critics < 1 or self.policy_delay < 1 or self.batch_size < 1 or self.buffer_size < 1:
            raise RisjamError("hyperparameters n_critics, policy_delay, batch_size, buffer_size must be >= 1")
        if not 0.0 < self.tau <= 1.0 or not 0.0 <= self.gamma <= 1.0:
            raise RisjamError(f"hyperparameters need 0 < tau <= 1 and 0 <= gamma <= 1 (tau={self.tau}, gamma={self.gamma})")
        try:
            self.reward_options  # shaping, gamma and terminal_penalty, checked where the reward is computed
        except RisjamError as exc:
            raise RisjamError(f"hyperparameter {exc}") from None
        if self.terminal_penalty and not self.terminal:
            raise RisjamError("hyperparameter terminal_penalty needs terminal=true and clock=true: the penalty is paid "
                              "at the last slot, which the learner tells apart only as a terminal state with the clock")

    @property
    def reward_options(self) -> RewardOptions:
        """The reward the learner trains on (the simulator computes it): shaping and terminal penalty, with its gamma."""
        return RewardOptions(self.shaping, self.gamma, self.terminal_penalty)

    @property
    def exploration_std(self) -> float:
        return math.sqrt(self.exploration_noise_var / (2.0 if self.noise_model == "complex" else 1.0))

    @property
    def target_std(self) -> float:
        return math.sqrt(self.target_noise_var / (2.0 if self.noise_model == "complex" else 1.0))

    def replace(self, **kw: Any) -> "TD3Config":
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict[str, Any]:
        """All hyperparameters, except the learner options left at their defaults (config.json as before them)."""
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()
                if not (k in LEARNER_OPTIONS and v == LEARNER_OPTIONS[k])}

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, Any] | None = None) -> "TD3Config":
        """Defaults of ``cls`` updated from ``{"critic_lr": "1e-4", "actor_hidden": "64,128,64"}`` (strings or values).

        An unknown key or an unparsable value raises :class:`RisjamError` naming it.
        """
        base = cls()
        if not overrides:
            return base
        known = {f.name: f for f in fields(cls)}
        kw: dict[str, Any] = {}
        for key, raw in overrides.items():
            if key not in known:
                raise RisjamError(f"unknown hyperparameter {key!r} for {cls.__name__}{did_you_mean(key, known)}; "
                                  f"known: {', '.join(sorted(known))}")
            kw[key] = _parse(key, raw, getattr(base, key))
        return base.replace(**kw)


#: the learner options beyond the paper and their (paper) defaults; see :class:`TD3Config`
LEARNER_OPTIONS: dict[str, Any] = {"clock": False, "terminal": False, "reward_scale": 1.0, "pre_activation_weight": 0.0,
                                   "shaping": "paper", "terminal_penalty": 0.0}


@dataclass(frozen=True)
class DDPGConfig(TD3Config):
    """DDPG (Sec. IV-B) = TD3 with one critic, policy delay 1 and no target policy smoothing."""

    n_critics: int = 1
    policy_delay: int = 1
    target_noise_var: float = 0.0


def config_for(algo: str, overrides: Mapping[str, Any] | None = None) -> TD3Config:
    """Hyperparameters of ``algo`` (td3, ddpg, baseline1, baseline2: the baselines use TD3, Sec. V)."""
    if algo == "ddpg":
        return DDPGConfig.from_overrides(overrides)
    if algo in ("td3", "baseline1", "baseline2"):
        return TD3Config.from_overrides(overrides)
    raise RisjamError(f"unknown algo {algo!r}; choose td3, ddpg, baseline1 or baseline2")


def _parse(key: str, raw: Any, default: Any) -> Any:
    if not isinstance(raw, str):
        return tuple(int(v) for v in raw) if isinstance(default, tuple) else type(default)(raw)
    try:
        if isinstance(default, bool):
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError(raw)
            return raw.lower() in ("true", "1")
        if isinstance(default, tuple):
            return tuple(int(v) for v in raw.replace("(", "").replace(")", "").split(",") if v.strip())
        if isinstance(default, int):
            return int(float(raw)) if float(raw).is_integer() else int(raw)
        if isinstance(default, float):
            return float(raw)
        return raw
    except ValueError:
        raise RisjamError(f"hyperparameter {key}: cannot parse {raw!r} as {type(default).__name__}") from None


# ---------------------------------------------------------------------------------------------------------------------
# Stacked MLPs with hand-written backprop
# ---------------------------------------------------------------------------------------------------------------------


#: a member's parameter slice is padded to a multiple of this many floats (two AVX-512 vectors: the unrolled
#: step of torch's vector loops; see StackedMLP)
MEMBER_ALIGN = 32


class StackedMLP:
    """E independent MLPs ``sizes[0] -> ... -> sizes[-1]``, ReLU hidden layers, optional tanh output.

    ``flat`` (E-major: member e's parameters are the contiguous slice ``flat.view(E, -1)[e]``) holds every weight
    ``W[i]`` (E, in, out) and bias ``b[i]`` (E, 1, out) as views; ``grad`` mirrors it.  Initialisation is PyTorch's
    ``nn.Linear`` default, U(-1/sqrt(in), 1/sqrt(in)) for weights and biases, drawn per member from its generator.

    A member's slice is padded (zeros, never read) to a multiple of :data:`MEMBER_ALIGN` floats, so that every element
    sits in the same SIMD lane of Adam's and the Polyak update's vector loops whatever E, and none falls in their
    scalar tail (which rounds differently): member e's numbers are then bit-identical in a stack of any size.
    Checkpoints and policy files hold the unpadded ``per_member`` parameters (:meth:`pack`, :meth:`unpack_`).
    """

    def __init__(self, sizes: Sequence[int], n_members: int, tanh_out: bool) -> None:
        self.sizes, self.E, self.tanh_out = tuple(sizes), n_members, tanh_out
        self.per_member = sum(i * o + o for i, o in zip(sizes[:-1], sizes[1:]))
        self.stride = -(-self.per_member // MEMBER_ALIGN) * MEMBER_ALIGN
        self.flat = torch.zeros(n_members * self.stride)
        self.grad = torch.zeros_like(self.flat)
        self.W, self.b = self._views(self.flat)
        self.gW, self.gb = self._views(self.grad)

    def _views(self, buf: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        m = buf.view(self.E, self.stride)
        Ws, bs, off = [], [], 0
        for i, o in zip(self.sizes[:-1], self.sizes[1:]):
            Ws.append(m[:, off : off + i * o].view(self.E, i, o))
            off += i * o
            bs.append(m[:, off : off + o].view(self.E, 1, o))
            off += o
        return Ws, bs

    def pack(self, buf: torch.Tensor | None = None) -> torch.Tensor:
        """``buf`` (default ``flat``; or a buffer of its layout, e.g. Adam's moments) without the padding, a copy."""
        return (self.flat if buf is None else buf).view(self.E, self.stride)[:, : self.per_member].reshape(-1).clone()

    def unpack_(self, packed: torch.Tensor, buf: torch.Tensor | None = None) -> None:
        """Inverse of :meth:`pack`: write ``packed`` (E * per_member) into ``buf`` (default ``flat``)."""
        (self.flat if buf is None else buf).view(self.E, self.stride)[:, : self.per_member].copy_(
            packed.view(self.E, self.per_member))

    def init_(self, generators: Sequence[torch.Generator]) -> None:
        """Initialise member e from ``generators[e]`` (layer by layer, weight then bias)."""
        assert len(generators) == self.E
        for e, g in enumerate(generators):
            for W, b in zip(self.W, self.b):
                bound = 1.0 / math.sqrt(W.shape[1])
                W[e].copy_(torch.rand(W.shape[1:], generator=g) * (2 * bound) - bound)
                b[e].copy_(torch.rand(b.shape[1:], generator=g) * (2 * bound) - bound)

    def clone(self) -> "StackedMLP":
        out = StackedMLP(self.sizes, self.E, self.tanh_out)
        out.flat.copy_(self.flat)
        return out


def mlp_forward(Ws: Sequence[torch.Tensor], bs: Sequence[torch.Tensor], x: torch.Tensor, tanh_out: bool,
                out: Sequence[torch.Tensor] | None = None) -> list[torch.Tensor]:
    """Activations ``[x, h_1, ..., y]`` of a stacked MLP; x (E, B, in) -> y (E, B, out).

    ``out``: preallocated (E, B, width) tensors receiving h_1, ..., y.  A width-1 output layer (a critic's Q) is the
    reduction y = sum_j h_j w_j + b: BLAS runs the (B, in) x (in, 1) product as a one-column GEMM, 4x slower.
    """
    acts = [x]
    last = len(Ws) - 1
    for i, (W, b) in enumerate(zip(Ws, bs)):
        o = None if out is None else out[i]
        if o is None and i == last and tanh_out:
            o = member_rows(x.shape[0], x.shape[1], W.shape[2])
        if W.shape[2] == 1:
            h = torch.sum(acts[-1] * W.transpose(1, 2), dim=2, keepdim=True, out=o).add_(b)
        else:
            h = torch.baddbmm(b, acts[-1], W, out=o)
        if i < last:
            h.relu_()
        elif tanh_out:
            h.tanh_()
        acts.append(h)
    return acts


def member_rows(E: int, B: int, width: int) -> torch.Tensor:
    """An empty (E, B, width) tensor whose members are the rows of a buffer with a row stride of a multiple of 32
    floats beyond B * width.

    So member e's numbers do not depend on E: BLAS kernels see every member's matrix at the same address alignment
    (MKL's results depend on it), and elementwise kernels cannot merge the members into one loop, so no member's
    elements land in a loop's scalar remainder in one stack and in its vector body in another (tanh rounds
    differently there).
    """
    stride = (B * width // 32 + 1) * 32
    return torch.empty(E, stride)[:, : B * width].view(E, B, width)


def mlp_backward(
    Ws: Sequence[torch.Tensor],
    acts: Sequence[torch.Tensor],
    d_out: torch.Tensor,
    gWs: Sequence[torch.Tensor] | None = None,
    gbs: Sequence[torch.Tensor] | None = None,
    input_rows: slice | None = None,
    work: Sequence[torch.Tensor] | None = None,
) -> torch.Tensor | None:
    """Backprop ``d_out`` = dL/d(pre-activation of the output layer) (E, B, out).

    Writes dL/dW, dL/db into ``gWs``/``gbs`` (if given) and returns dL/dx[..., input_rows] if ``input_rows`` is given.
    ``work``: preallocated (E, B, width) tensors for dL/dh_1, ..., dL/dh_{L-1}.  Through a width-1 output layer the
    products with w are a GEMV (dL/dw^T = delta^T h) and an outer product (delta w^T, a broadcast multiply).
    """
    delta = d_out
    for i in range(len(Ws) - 1, -1, -1):
        W = Ws[i]
        if gWs is not None:
            if W.shape[2] == 1:
                torch.bmm(delta.transpose(1, 2), acts[i], out=gWs[i].view(W.shape[0], 1, W.shape[1]))
            else:
                torch.bmm(acts[i].transpose(1, 2), delta, out=gWs[i])
            torch.sum(delta, dim=1, keepdim=True, out=gbs[i])
        if i > 0:
            o = None if work is None else work[i - 1]
            d_h = torch.mul(delta, W.transpose(1, 2), out=o) if W.shape[2] == 1 else torch.bmm(delta, W.transpose(1, 2), out=o)
            delta = torch.ops.aten.threshold_backward.grad_input(d_h, acts[i], 0.0, grad_input=d_h)  # ReLU'
        elif input_rows is not None:
            return torch.bmm(delta, Ws[0][:, input_rows].transpose(1, 2))
    return None


class FlatAdam:
    """Adam (Kingma & Ba, no weight decay) on one flat parameter buffer: one fused kernel per step.

    Uses PyTorch's fused CPU Adam kernel (``torch.optim.Adam(fused=True)``'s), i.e. the same update as
    ``torch.optim.Adam`` up to float rounding (tested).
    """

    def __init__(self, params: torch.Tensor, grad: torch.Tensor, lr: float, betas: tuple[float, float], eps: float):
        self.params, self.grad, self.lr, self.betas, self.eps = params, grad, lr, betas, eps
        self.m = torch.zeros_like(params)
        self.v = torch.zeros_like(params)
        self.step_t = torch.zeros((), dtype=torch.float32)
        self._lists = ([params], [grad], [self.m], [self.v], [self.step_t])

    @property
    def step_count(self) -> int:
        return int(self.step_t)

    def step(self) -> None:
        p, g, m, v, st = self._lists
        self.step_t.add_(1.0)
        torch._fused_adam_(p, g, m, v, [], st, lr=self.lr, beta1=self.betas[0], beta2=self.betas[1],
                           weight_decay=0.0, eps=self.eps, amsgrad=False, maximize=False)

    def state_dict(self) -> dict[str, Any]:
        return {"m": self.m.clone(), "v": self.v.clone(), "step_count": self.step_count}

    def load_state_dict(self, st: Mapping[str, Any]) -> None:
        self.m.copy_(st["m"])
        self.v.copy_(st["v"])
        self.step_t.fill_(float(st["step_count"]))


# ---------------------------------------------------------------------------------------------------------------------
# The ensemble agent
# ---------------------------------------------------------------------------------------------------------------------


class TD3Ensemble:
    """S independent TD3 (or DDPG) agents with stacked weights, per-seed replay buffers and per-seed generators.

    ``terminal`` (default ``cfg.terminal``): the replay stores a done flag per transition and the critic target does
    not bootstrap from a terminal state.  A Gymnasium task with true terminations (a pole that falls,
    :mod:`risjam.protocol.reference_tasks`) needs it without the RIS learner's ``clock`` option, which only concerns
    the RIS simulator's state.
    """

    def __init__(self, obs_dim: int, act_dim: int, cfg: TD3Config, seeds: Sequence[int],
                 terminal: bool | None = None) -> None:
        self.obs_dim, self.act_dim, self.cfg, self.seeds = obs_dim, act_dim, cfg, tuple(int(s) for s in seeds)
        self.terminal = cfg.terminal if terminal is None else bool(terminal)
        S, nc = len(self.seeds), cfg.n_critics
        self.S = S
        self.generators = [torch.Generator().manual_seed(s) for s in self.seeds]
        self.actor = StackedMLP([obs_dim, *cfg.actor_hidden, act_dim], S, tanh_out=True)
        self.critic = StackedMLP([obs_dim + act_dim, *cfg.critic_hidden, 1], S * nc, tanh_out=False)
        self.actor.init_(self.generators)
        self.critic.init_([g for g in self.generators for _ in range(nc)])  # member s*nc+k = critic k of seed s
        self.actor_target, self.critic_target = self.actor.clone(), self.critic.clone()
        betas = (cfg.adam_beta1, cfg.adam_beta2)
        self.actor_opt = FlatAdam(self.actor.flat, self.actor.grad, cfg.actor_lr, betas, cfg.adam_eps)
        self.critic_opt = FlatAdam(self.critic.flat, self.critic.grad, cfg.critic_lr, betas, cfg.adam_eps)
        self.replay = StackedReplay(S, cfg.buffer_size, obs_dim, act_dim, with_done=self.terminal)
        self.n_updates = 0
        self.critic_loss_sum = torch.zeros(S, dtype=torch.float64)  # running sum; NaN/inf guard read once per episode
        # critic 1 of every seed: member s*nc (strided views, used by the actor loss, eq. (eq-gradient))
        self._q1_W = [W.view(S, nc, *W.shape[1:])[:, 0] for W in self.critic.W]
        self._q1_b = [b.view(S, nc, *b.shape[1:])[:, 0] for b in self.critic.b]
        self._d_q = torch.full((S, cfg.batch_size, 1), -1.0 / cfg.batch_size)  # d(-mean_i Q_1)/dQ_1
        self._scratch: dict[str, torch.Tensor] = {}  # see _buf
        self._layer_bufs: dict[tuple, list[torch.Tensor]] = {}  # see _bufs

    # -- acting -------------------------------------------------------------------------------------------------------
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Noise-free mu(s; theta_a): obs (S, B, obs_dim) -> actions (S, B, act_dim) in [-1, 1]."""
        x = member_rows(*obs.shape).copy_(obs)  # aligned per member (see member_rows)
        return mlp_forward(self.actor.W, self.actor.b, x, True)[-1]

    def draw_episode_noise(self, n_steps: int) -> dict[str, torch.Tensor]:
        """All random numbers of one episode, drawn member by member from the member's own generator.

        Drawn in full every episode (whether in warm-up or not), so a member's stream only depends on its seed and the
        episode index: resuming at an episode boundary only needs the generator states.
        """
        B, A, cfg = self.cfg.batch_size, self.act_dim, self.cfg
        out: dict[str, list[torch.Tensor]] = {"uniform_action": [], "explore": [], "sample": [], "target": []}
        for g in self.generators:
            out["uniform_action"].append(torch.rand(n_steps, A, generator=g) * 2.0 - 1.0)
            out["explore"].append(torch.randn(n_steps, A, generator=g) * cfg.exploration_std)
            out["sample"].append(torch.rand(n_steps, B, generator=g, dtype=torch.float64))
            if cfg.target_std > 0:
                out["target"].append(
                    (torch.randn(n_steps, B, A, generator=g) * cfg.target_std).clamp_(-cfg.target_noise_clip, cfg.target_noise_clip)
                )
        # (n_steps, S, ...) so that step t's slice is contiguous
        return {k: torch.stack(v, dim=1).contiguous() for k, v in out.items() if v}

    # -- learning -----------------------------------------------------------------------------------------------------
    def update(self, sample_u: torch.Tensor, target_noise: torch.Tensor | None) -> None:
        """One TD3 gradient step for every member.

        sample_u (S, batch) float64 uniforms -> replay indices; target_noise (S, batch, act_dim), already scaled and
        clipped to [-c, c] (None for DDPG).  Every intermediate lives in a buffer of :meth:`_buf` (no allocation).
        """
        cfg, S, nc, B, od, ad = self.cfg, self.S, self.cfg.n_critics, self.cfg.batch_size, self.obs_dim, self.act_dim
        batch = self.replay.sample(sample_u, out=self._buf("batch", S, B, self.replay.width))
        reward, next_obs = batch[:, :, od + ad], batch[:, :, od + ad + 1 : 2 * od + ad + 1]
        done = batch[:, :, -1] if self.terminal else None  # [obs | act | reward | next_obs (| done)]

        y = self.target_q(reward, next_obs, target_noise, done)

        # critic loss L(theta_c) = sum_k mean_i (Q_k(s_i, a_i) - y_i)^2, eq. (eq-loss 2); summed over members
        acts = self._critic_all(self.critic, batch[:, :, : od + ad], "critic")
        td = torch.sub(acts[-1].view(S, nc, B), y.unsqueeze(1), out=self._buf("td", S, nc, B))
        d_q = torch.mul(td, 2.0 / B, out=self._buf("d_q", S * nc, B, 1).view(S, nc, B)).view(S * nc, B, 1)
        mlp_backward(self.critic.W, acts, d_q, self.critic.gW, self.critic.gb, work=self._bufs("critic", "d", S * nc, B))
        self.critic_opt.step()
        self.critic_loss_sum.add_(td.square_().sum(dim=(1, 2)), alpha=1.0 / B)
        self.n_updates += 1

        if self.n_updates % cfg.policy_delay == 0:
            # actor: ascend Q_1(s, mu(s)), eq. (eq-gradient-approx); dL/da = -(1/B) dQ_1/da, back through tanh
            lam = cfg.pre_activation_weight
            q_in = self._buf("q1_in", S, B, od + ad)  # [s | mu(s)]: the actor writes its output into the right half
            q_in[:, :, :od] = batch[:, :, :od]
            a_acts = mlp_forward(self.actor.W, self.actor.b, q_in[:, :, :od], lam == 0.0, self._bufs("actor", "h", S, B))
            if lam == 0.0:
                a = q_in[:, :, od:].copy_(a_acts[-1])
            else:  # keep the pre-tanh x for the penalty lambda (1/B) sum_i ||x_i||^2 (rlkit)
                x = a_acts[-1]
                a = torch.tanh(x, out=q_in[:, :, od:])
            q_acts = mlp_forward(self._q1_W, self._q1_b, q_in, False, self._bufs("q1", "h", S, B))
            d_a = mlp_backward(self._q1_W, q_acts, self._d_q, input_rows=slice(od, None), work=self._bufs("q1", "d", S, B))
            d_x = d_a.mul_(1.0 - a * a)
            if lam != 0.0:
                d_x.add_(x, alpha=2.0 * lam / B)  # d/dx of lambda (1/B) sum_i ||x_i||^2
            mlp_backward(self.actor.W, a_acts, d_x, self.actor.gW, self.actor.gb, work=self._bufs("actor", "d", S, B))
            self.actor_opt.step()
            # Polyak: theta' <- tau theta + (1 - tau) theta'
            self.critic_target.flat.lerp_(self.critic.flat, cfg.tau)
            self.actor_target.flat.lerp_(self.actor.flat, cfg.tau)

    def target_q(self, reward: torch.Tensor, next_obs: torch.Tensor, target_noise: torch.Tensor | None,
                 done: torch.Tensor | None = None) -> torch.Tensor:
        """y = r + gamma * min_k Q'_k(s', a'), a' = clip(mu'(s') + clip(eps, -c, c), -1, 1) (Sec. IV-C); (S, B).

        DDPG: one critic, no noise, y = r + gamma Q'(s', mu'(s')) (below eq. (eq-loss 1)).  In the paper's learner
        time-limit truncation is not a terminal state, so every transition bootstraps.  Learner options:
        ``reward_scale`` c gives y = c r + ...; ``done`` (S, B) in {0, 1} (the ``terminal`` option) gives
        y = c r + gamma (1 - d) min_k Q'_k: no bootstrap from the end of the mission.
        """
        cfg, od = self.cfg, self.obs_dim
        S, nc, B = self.S, cfg.n_critics, reward.shape[1]
        x = self._buf("target_in", S, B, od + self.act_dim)  # [s' | a']
        x[:, :, :od] = next_obs
        next_a = x[:, :, od:].copy_(self._actor_target_all(next_obs)[-1])
        if target_noise is not None:
            next_a.add_(target_noise).clamp_(-1.0, 1.0)
        q_next = self._critic_all(self.critic_target, x, "target")[-1].view(S, nc, B)
        q_min = torch.amin(q_next, dim=1, out=self._buf("q_min", S, B)) if nc > 1 else q_next[:, 0]
        if done is not None:
            q_min = q_min * (1.0 - done)
        if cfg.reward_scale != 1.0:
            reward = reward * cfg.reward_scale
        return torch.add(reward, q_min, alpha=cfg.gamma, out=self._buf("y", S, B))

    def act_target(self, obs: torch.Tensor) -> torch.Tensor:
        return mlp_forward(self.actor_target.W, self.actor_target.b, obs, True)[-1]

    def _actor_target_all(self, obs: torch.Tensor) -> list[torch.Tensor]:
        return mlp_forward(self.actor_target.W, self.actor_target.b, obs, True,
                           self._bufs("actor_target", "h", self.S, obs.shape[1]))

    def _critic_all(self, net: StackedMLP, x: torch.Tensor, key: str) -> list[torch.Tensor]:
        """All S * n_critics critics on x (S, B, in) (each seed's critics share their seed's input)."""
        S, nc, B = self.S, self.cfg.n_critics, x.shape[1]
        x_all = self._buf(key + "_x", S, nc, B, x.shape[2])
        x_all.copy_(x.unsqueeze(1))  # broadcast over the critics
        return mlp_forward(net.W, net.b, x_all.view(S * nc, B, -1), False, self._bufs(key, "h", S * nc, B))

    def _buf(self, key: str, *shape: int) -> torch.Tensor:
        """The preallocated scratch tensor ``key`` (reallocated only when its shape changes): a step reuses the same
        few MB instead of allocating, and page-faulting, fresh ones (which had cost a third of the step)."""
        t = self._scratch.get(key)
        if t is None or t.shape != shape:
            t = self._scratch[key] = torch.empty(shape)
        return t

    def _bufs(self, net: str, kind: str, E: int, B: int) -> list[torch.Tensor]:
        """Scratch (E, B, width) per layer of ``net`` (an actor or critic), "h": outputs h_1..y, "d": dL/dh_1.."""
        key = (net, kind, E, B)
        if key not in self._layer_bufs:
            sizes = (self.actor if net.startswith("actor") else self.critic).sizes
            widths = sizes[1:] if kind == "h" else sizes[1:-1]
            bufs = [self._buf(f"{net}.{kind}{i}", E, B, w) for i, w in enumerate(widths)]
            if kind == "h" and net.startswith("actor"):
                bufs[-1] = member_rows(E, B, widths[-1])  # the tanh output (see member_rows)
            self._layer_bufs[key] = bufs
        return self._layer_bufs[key]

    # -- state --------------------------------------------------------------------------------------------------------
    def state_dict(self, with_replay: bool = True) -> dict[str, Any]:
        st = {
            "seeds": list(self.seeds),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "config": self.cfg.to_dict(),
            "actor": self.actor.pack(),
            "critic": self.critic.pack(),
            "actor_target": self.actor_target.pack(),
            "critic_target": self.critic_target.pack(),
            "actor_opt": self._opt_state(self.actor, self.actor_opt),
            "critic_opt": self._opt_state(self.critic, self.critic_opt),
            "n_updates": self.n_updates,
            "generators": [g.get_state() for g in self.generators],
        }
        if with_replay:
            st["replay"] = self.replay.state_dict()
        return st

    @staticmethod
    def _opt_state(net: StackedMLP, opt: FlatAdam) -> dict[str, Any]:
        return {"m": net.pack(opt.m), "v": net.pack(opt.v), "step_count": opt.step_count}

    def load_state_dict(self, st: Mapping[str, Any]) -> None:
        if list(st["seeds"]) != list(self.seeds) or st["obs_dim"] != self.obs_dim or st["act_dim"] != self.act_dim:
            raise RisjamError(f"checkpoint is for seeds {st['seeds']}, dims ({st['obs_dim']}, {st['act_dim']})")
        for name in ("actor", "critic", "actor_target", "critic_target"):
            getattr(self, name).unpack_(st[name])
        for net, opt, key in ((self.actor, self.actor_opt, "actor_opt"), (self.critic, self.critic_opt, "critic_opt")):
            net.unpack_(st[key]["m"], opt.m)
            net.unpack_(st[key]["v"], opt.v)
            opt.step_t.fill_(float(st[key]["step_count"]))
        self.n_updates = int(st["n_updates"])
        for g, s in zip(self.generators, st["generators"]):
            g.set_state(s)
        if "replay" in st:
            self.replay.load_state_dict(st["replay"])
