"""The optimised TD3/DDPG update (preallocated buffers, width-1 layers as reductions, one replay gather) against an
independent nn-free autograd implementation of the same algorithm (Sec. IV-B, IV-C; Fujimoto et al. 2018, Alg. 1).

The reference copies one ensemble member's weights and then does everything itself: it draws the member's random
numbers from a clone of the member's generator in the documented order (``draw_episode_noise``) and clips the target
noise itself, indexes the member's replay rows itself, forms y = r + gamma min_k Q'_k(s', clip(mu'(s') + clip(eps,
-c, c), -1, 1)), takes autograd gradients of the critics' and actor's losses, applies Adam (Kingma & Ba, Alg. 1,
written out) and the Polyak averaging on every ``policy_delay``-th step.

Tolerances (float32, eps = 1.2e-7): the two implementations sum the same products in other orders (batched GEMMs,
reductions), so gradients agree to a few ulp of their largest terms; rtol 1e-4 with an absolute floor of 1e-5 times
the largest gradient leaves 100x headroom over that while a wrong factor, a missing clip or a wrong target changes
them at O(1e-2) or more.  Adam is invariant to a gradient's scale and its first step moves every weight by exactly
+-lr, so gradients are compared directly after every step (a scale bug is invisible in the weights).  Weights after
four steps: |difference| <= 1e-6 + 1e-5 |w|; one Adam step of the actor is lr = 1e-4, of the critics 1e-3, so any
missing, extra or wrongly-signed step of any weight is 100x beyond the tolerance, while the rounding differences of
the gradients move the Adam steps by ~lr * 1e-6.
"""

from __future__ import annotations

import math

import pytest
import torch

from risjam.systems.td3 import TD3Ensemble, config_for

torch.set_num_threads(1)

OBS, ACT, SEEDS, STEPS = 7, 5, (3, 4), 4


def _adam(p: torch.Tensor, g: torch.Tensor, st: dict, lr: float, b1: float, b2: float, eps: float) -> None:
    """Adam, Kingma & Ba (2015) Algorithm 1, in place on p."""
    st["t"] = st.get("t", 0) + 1
    st["m"] = b1 * st.get("m", torch.zeros_like(p)) + (1 - b1) * g
    st["v"] = b2 * st.get("v", torch.zeros_like(p)) + (1 - b2) * g * g
    m_hat, v_hat = st["m"] / (1 - b1 ** st["t"]), st["v"] / (1 - b2 ** st["t"])
    p -= lr * m_hat / (v_hat.sqrt() + eps)


def _mlp(params: list[torch.Tensor], x: torch.Tensor, tanh_out: bool) -> torch.Tensor:
    """params = [W_1, b_1, W_2, b_2, ...], W_i (in, out); ReLU hidden layers."""
    n = len(params) // 2
    for i in range(n):
        x = x @ params[2 * i] + params[2 * i + 1]
        x = torch.relu(x) if i < n - 1 else (torch.tanh(x) if tanh_out else x)
    return x


class Reference:
    """TD3 (or DDPG) of ensemble member ``s``, on plain tensors and autograd."""

    def __init__(self, agent: TD3Ensemble, s: int):
        cfg, nc = agent.cfg, agent.cfg.n_critics
        self.cfg, self.od, self.ad = cfg, agent.obs_dim, agent.act_dim

        def grab(net, e):
            return [t[e].detach().clone() for pair in zip(net.W, net.b) for t in pair]

        self.actor, self.actor_t = grab(agent.actor, s), grab(agent.actor_target, s)
        self.critics = [grab(agent.critic, s * nc + k) for k in range(nc)]
        self.critics_t = [grab(agent.critic_target, s * nc + k) for k in range(nc)]
        self.adam = {"actor": [{} for _ in self.actor], "critic": [[{} for _ in c] for c in self.critics]}
        self.storage = agent.replay.storage[s]  # the member's own rows [s | a | r | s'] (read, never written here)
        self.gen = torch.Generator().set_state(agent.generators[s].get_state())
        self.n = 0
        self.last_critic_grads: list[list[torch.Tensor]] = []
        self.last_actor_grads: list[torch.Tensor] | None = None

    def episode_noise(self, n_steps: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The member's draws in ``draw_episode_noise``'s order; target noise clipped here, eps ~ N(0, sigma^2)."""
        cfg, B = self.cfg, self.cfg.batch_size
        torch.rand(n_steps, self.ad, generator=self.gen)  # warm-up uniform actions (unused here)
        torch.randn(n_steps, self.ad, generator=self.gen)  # exploration noise (unused here)
        u = torch.rand(n_steps, B, generator=self.gen, dtype=torch.float64)
        if cfg.target_std == 0:
            return u, None
        eps = torch.randn(n_steps, B, self.ad, generator=self.gen) * cfg.target_std
        return u, eps.clamp(-cfg.target_noise_clip, cfg.target_noise_clip)

    def update(self, u: torch.Tensor, noise: torch.Tensor | None, size: int) -> None:
        cfg, od, ad = self.cfg, self.od, self.ad
        rows = self.storage[(u * size).floor().long()]
        obs, act, rew, nobs = rows[:, :od], rows[:, od:od + ad], rows[:, od + ad], rows[:, od + ad + 1:2 * od + ad + 1]
        with torch.no_grad():
            na = _mlp(self.actor_t, nobs, True)
            if noise is not None:
                na = (na + noise).clamp(-1.0, 1.0)
            qn = torch.stack([_mlp(c, torch.cat([nobs, na], 1), False)[:, 0] for c in self.critics_t])
            y = rew + cfg.gamma * qn.min(0).values
        params = [[p.clone().requires_grad_() for p in c] for c in self.critics]
        loss = sum(((_mlp(c, torch.cat([obs, act], 1), False)[:, 0] - y) ** 2).mean() for c in params)
        grads = torch.autograd.grad(loss, [p for c in params for p in c])
        self.last_critic_grads = [list(grads[k * len(c):(k + 1) * len(c)]) for k, c in enumerate(params)]
        for c, gs, sts in zip(self.critics, self.last_critic_grads, self.adam["critic"]):
            for p, g, st in zip(c, gs, sts):
                _adam(p, g, st, cfg.critic_lr, cfg.adam_beta1, cfg.adam_beta2, cfg.adam_eps)
        self.n += 1
        self.last_actor_grads = None
        if self.n % cfg.policy_delay:
            return
        a_params = [p.clone().requires_grad_() for p in self.actor]
        a_loss = -_mlp(self.critics[0], torch.cat([obs, _mlp(a_params, obs, True)], 1), False).mean()
        self.last_actor_grads = list(torch.autograd.grad(a_loss, a_params))
        for p, g, st in zip(self.actor, self.last_actor_grads, self.adam["actor"]):
            _adam(p, g, st, cfg.actor_lr, cfg.adam_beta1, cfg.adam_beta2, cfg.adam_eps)
        for net, tgt in [(self.actor, self.actor_t)] + list(zip(self.critics, self.critics_t)):
            for p, pt in zip(net, tgt):
                pt.mul_(1 - cfg.tau).add_(cfg.tau * p)


def _member(net, e: int, grad: bool = False) -> list[torch.Tensor]:
    W, b = (net.gW, net.gb) if grad else (net.W, net.b)
    return [t[e] for pair in zip(W, b) for t in pair]


def _close(mine: list[torch.Tensor], ref: list[torch.Tensor], what: str, rtol: float, atol: float) -> None:
    for i, (a, b) in enumerate(zip(mine, ref)):
        torch.testing.assert_close(a, b.reshape(a.shape), rtol=rtol, atol=atol, msg=lambda m: f"{what}[{i}]: {m}")


def _grads_close(mine: list[torch.Tensor], ref: list[torch.Tensor], what: str) -> None:
    scale = max(float(g.abs().max()) for g in ref)
    assert scale > 0, what
    _close(mine, ref, what, rtol=1e-4, atol=1e-5 * scale)


@pytest.mark.numeric
@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_update_equals_independent_autograd_td3(algo):
    cfg = config_for(algo, {"batch_size": "32"})  # the paper's networks: actor 64-128-64, critics 64-128
    agent = TD3Ensemble(OBS, ACT, cfg, SEEDS)
    g = torch.Generator().manual_seed(11)
    for _ in range(100):
        agent.replay.add(torch.randn(2, OBS, generator=g), torch.rand(2, ACT, generator=g) * 2 - 1,
                         torch.randn(2, generator=g), torch.randn(2, OBS, generator=g))
    agent.actor_target.b[-1][:, :, :2].add_(1.5)  # two target actions near +1: the clip of mu' + eps to [-1, 1] acts
    refs = [Reference(agent, s) for s in range(len(SEEDS))]
    ref_noise = [r.episode_noise(STEPS) for r in refs]
    noise = agent.draw_episode_noise(STEPS)
    nc = cfg.n_critics
    for t in range(STEPS):
        agent.update(noise["sample"][t], noise["target"][t] if "target" in noise else None)
        for s, ref in enumerate(refs):
            u, eps = ref_noise[s]
            ref.update(u[t], None if eps is None else eps[t], agent.replay.size)
            for k in range(nc):
                _grads_close(_member(agent.critic, s * nc + k, grad=True), ref.last_critic_grads[k],
                             f"step {t + 1} seed {s} critic {k} gradient")
            assert (ref.last_actor_grads is not None) == ((t + 1) % cfg.policy_delay == 0)
            if ref.last_actor_grads is not None:
                _grads_close(_member(agent.actor, s, grad=True), ref.last_actor_grads, f"step {t + 1} seed {s} actor gradient")
    assert agent.n_updates == STEPS
    for s, ref in enumerate(refs):
        pairs = [(agent.actor, s, ref.actor, "actor"), (agent.actor_target, s, ref.actor_t, "actor target")]
        for k in range(nc):
            pairs += [(agent.critic, s * nc + k, ref.critics[k], f"critic {k}"),
                      (agent.critic_target, s * nc + k, ref.critics_t[k], f"critic target {k}")]
        for net, e, ref_params, what in pairs:
            _close(_member(net, e), ref_params, f"seed {s} {what}", rtol=1e-5, atol=1e-6)


def test_reference_sees_the_actor_move_by_adam_steps():
    """The weights' tolerance is far below one Adam step: after the first actor step every weight whose gradient is
    well above Adam's eps (1e-8) has moved by lr = 1e-4 (the first step is lr g / (|g| + eps)), 100x the 1e-6
    tolerance."""
    cfg = config_for("ddpg", {"batch_size": "32"})  # policy delay 1: the actor steps at once
    agent = TD3Ensemble(OBS, ACT, cfg, SEEDS[:1])
    for _ in range(50):
        agent.replay.add(torch.randn(1, OBS), torch.rand(1, ACT) * 2 - 1, torch.randn(1), torch.randn(1, OBS))
    before = agent.actor.flat.clone()
    agent.update(agent.draw_episode_noise(1)["sample"][0], None)
    moved = (agent.actor.flat - before).abs()
    live = agent.actor.grad.abs() > 1e-6
    assert live.float().mean() > 0.5
    torch.testing.assert_close(moved[live], torch.full_like(moved[live], cfg.actor_lr), rtol=1e-2, atol=0)
    assert math.isclose(cfg.actor_lr, 1e-4)
