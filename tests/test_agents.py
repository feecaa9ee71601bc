"""TD3/DDPG core: configs, hand-written backprop vs autograd, the TD3/DDPG targets by hand, one full update vs a
CleanRL-style autograd reference, and the stacked ensemble vs independent single-seed agents."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from risjam.systems.replay import StackedReplay
from risjam.systems.td3 import (DDPGConfig, FlatAdam, StackedMLP, TD3Config, TD3Ensemble, config_for, mlp_backward,
                               mlp_forward)
from risjam.errors import RisjamError

torch.set_num_threads(1)


# --- configs ---------------------------------------------------------------------------------------------------------


def test_config_defaults_follow_table_ii():
    c = TD3Config()
    assert (c.gamma, c.tau, c.batch_size, c.buffer_size, c.actor_lr) == (0.99, 5e-3, 128, 100_000, 1e-4)
    assert c.actor_hidden == (64, 128, 64) and c.critic_hidden == (64, 128)
    assert (c.n_critics, c.policy_delay, c.target_noise_clip) == (2, 2, 0.5)
    assert math.isclose(c.exploration_std, math.sqrt(0.2)) and math.isclose(c.target_std, math.sqrt(0.2))
    assert math.isclose(c.replace(noise_model="complex").exploration_std, math.sqrt(0.1))
    d = DDPGConfig()
    assert (d.n_critics, d.policy_delay, d.target_std) == (1, 1, 0.0)
    assert isinstance(config_for("ddpg"), DDPGConfig) and type(config_for("baseline2")) is TD3Config


def test_config_overrides_from_strings_and_unknown_key():
    c = TD3Config.from_overrides({"critic_lr": "1e-4", "batch_size": "64", "actor_hidden": "32,32", "noise_model": "complex"})
    assert (c.critic_lr, c.batch_size, c.actor_hidden, c.noise_model) == (1e-4, 64, (32, 32), "complex")
    assert DDPGConfig.from_overrides({"tau": "0.01"}).n_critics == 1
    with pytest.raises(RisjamError, match="critic_learning_rate"):
        TD3Config.from_overrides({"critic_learning_rate": "1e-3"})
    with pytest.raises(RisjamError, match="batch_size"):
        TD3Config.from_overrides({"batch_size": "many"})
    with pytest.raises(RisjamError, match="noise_model"):
        TD3Config.from_overrides({"noise_model": "pink"})


# --- hand-written backprop and Adam ----------------------------------------------------------------------------------


@pytest.mark.parametrize("tanh_out", [True, False])
def test_manual_backward_matches_autograd(tanh_out):
    g = torch.Generator().manual_seed(0)
    net = StackedMLP([5, 8, 16, 3], 3, tanh_out=tanh_out)
    net.init_([g, g, g])
    x = torch.randn(3, 11, 5, generator=g)
    r = torch.randn(3, 11, 3, generator=g)
    acts = mlp_forward(net.W, net.b, x, tanh_out)
    y = acts[-1]
    d_pre = r * (1 - y * y) if tanh_out else r  # loss = sum(r * y)
    d_x = mlp_backward(net.W, acts, d_pre, net.gW, net.gb, input_rows=slice(2, None))

    Ws = [W.detach().clone().requires_grad_() for W in net.W]
    bs = [b.detach().clone().requires_grad_() for b in net.b]
    xa = x.clone().requires_grad_()
    h = xa
    for i, (W, b) in enumerate(zip(Ws, bs)):
        h = torch.baddbmm(b, h, W)
        h = torch.relu(h) if i < len(Ws) - 1 else (torch.tanh(h) if tanh_out else h)
    (h * r).sum().backward()
    for i in range(len(Ws)):
        torch.testing.assert_close(net.gW[i], Ws[i].grad, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(net.gb[i], bs[i].grad, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(d_x, xa.grad[:, :, 2:], rtol=1e-5, atol=1e-6)


def test_flat_adam_matches_torch_adam():
    g = torch.Generator().manual_seed(1)
    p = torch.randn(50, generator=g)
    ref = p.clone().requires_grad_()
    opt = torch.optim.Adam([ref], lr=1e-2)
    grad = torch.zeros(50)
    ours = FlatAdam(p, grad, 1e-2, (0.9, 0.999), 1e-8)
    for _ in range(20):
        gr = torch.randn(50, generator=g)
        grad.copy_(gr)
        ours.step()
        ref.grad = gr.clone()
        opt.step()
    torch.testing.assert_close(p, ref.detach(), rtol=1e-6, atol=1e-7)
    assert ours.step_count == 20


# --- replay ----------------------------------------------------------------------------------------------------------


def test_replay_add_sample_and_state():
    rb = StackedReplay(2, 5, obs_dim=2, act_dim=1)
    for t in range(7):  # wraps around
        rb.add(torch.full((2, 2), float(t)), torch.full((2, 1), -t), torch.tensor([t, 10.0 + t]), torch.full((2, 2), t + 1.0))
    assert rb.size == 5 and rb.pos == 2
    rows = rb.sample(torch.tensor([[0.0, 0.999999], [0.5, 0.2]], dtype=torch.float64))
    assert rows.shape == (2, 2, 6)
    assert rows[0, 0, 0] == 5.0 and rows[0, 1, 0] == 4.0  # rows 0 and 4 of the ring: t = 5, 4
    assert rows[1, 0, 3] - 10.0 == rows[1, 0, 0]  # member 1 reads its own storage
    rb2 = StackedReplay(2, 5, 2, 1)
    rb2.load_state_dict(rb.state_dict())
    assert torch.equal(rb2.storage, rb.storage) and (rb2.pos, rb2.size) == (2, 5)


# --- TD3 / DDPG targets by hand --------------------------------------------------------------------------------------


def _np_mlp(net: StackedMLP, e: int, x: np.ndarray, tanh_out: bool) -> np.ndarray:
    h = x.astype(np.float64)
    for i, (W, b) in enumerate(zip(net.W, net.b)):
        h = h @ W[e].double().numpy() + b[e, 0].double().numpy()
        h = np.maximum(h, 0) if i < len(net.W) - 1 else (np.tanh(h) if tanh_out else h)
    return h


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_target_by_hand(algo):
    cfg = config_for(algo, {"actor_hidden": "4,5,4", "critic_hidden": "6,5", "batch_size": "4"})
    agent = TD3Ensemble(3, 2, cfg, seeds=[7, 8])
    g = torch.Generator().manual_seed(3)
    agent.actor_target.flat.copy_(torch.randn(agent.actor.flat.shape, generator=g))  # distinct from the online nets
    agent.critic_target.flat.copy_(torch.randn(agent.critic.flat.shape, generator=g))
    next_obs = torch.randn(2, 4, 3, generator=g)
    reward = torch.randn(2, 4, generator=g)
    noise = (torch.randn(2, 4, 2, generator=g) * 0.8).clamp(-0.5, 0.5) if algo == "td3" else None
    y = agent.target_q(reward, next_obs, noise)
    for s in range(2):
        for i in range(4):
            a = _np_mlp(agent.actor_target, s, next_obs[s, i].numpy(), True)
            if algo == "td3":
                a = np.clip(a + noise[s, i].numpy(), -1, 1)
            x = np.concatenate([next_obs[s, i].numpy(), a])
            qs = [_np_mlp(agent.critic_target, s * cfg.n_critics + k, x, False)[0] for k in range(cfg.n_critics)]
            assert len(qs) == (2 if algo == "td3" else 1)
            expect = reward[s, i].item() + 0.99 * min(qs)
            assert abs(y[s, i].item() - expect) < 1e-5


# --- one full update vs an autograd reference (CleanRL-style) --------------------------------------------------------


class _RefTD3:
    """Autograd TD3 of one seed, copied from member ``s`` of an ensemble (the reference of test_update_matches...)."""

    def __init__(self, agent: TD3Ensemble, s: int):
        nc, cfg = agent.cfg.n_critics, agent.cfg
        self.cfg, self.nc, self.od = cfg, nc, agent.obs_dim

        def grab(net, e):
            return [t[e].detach().clone().requires_grad_() for t in net.W], [t[e].detach().clone().requires_grad_() for t in net.b]

        self.actor = grab(agent.actor, s)
        self.actor_t = grab(agent.actor_target, s)
        self.critics = [grab(agent.critic, s * nc + k) for k in range(nc)]
        self.critics_t = [grab(agent.critic_target, s * nc + k) for k in range(nc)]
        self.opt_a = torch.optim.Adam(self.actor[0] + self.actor[1], lr=cfg.actor_lr)
        self.opt_c = torch.optim.Adam([p for c in self.critics for p in c[0] + c[1]], lr=cfg.critic_lr)
        self.n = 0

    @staticmethod
    def f(net, x, tanh_out):
        Ws, bs = net
        h = x
        for i, (W, b) in enumerate(zip(Ws, bs)):
            h = h @ W + b
            h = torch.relu(h) if i < len(Ws) - 1 else (torch.tanh(h) if tanh_out else h)
        return h

    def update(self, batch, noise):
        od, cfg = self.od, self.cfg
        obs, act, rew, nobs = batch[:, :od], batch[:, od:-od - 1], batch[:, -od - 1], batch[:, -od:]
        with torch.no_grad():
            na = self.f(self.actor_t, nobs, True)
            if noise is not None:
                na = (na + noise).clamp(-1, 1)
            qn = torch.stack([self.f(c, torch.cat([nobs, na], 1), False)[:, 0] for c in self.critics_t]).min(0).values
            y = rew + cfg.gamma * qn
        loss = sum(((self.f(c, torch.cat([obs, act], 1), False)[:, 0] - y) ** 2).mean() for c in self.critics)
        self.opt_c.zero_grad()
        loss.backward()
        self.opt_c.step()
        self.n += 1
        if self.n % cfg.policy_delay == 0:
            a_loss = -self.f(self.critics[0], torch.cat([obs, self.f(self.actor, obs, True)], 1), False).mean()
            self.opt_a.zero_grad()
            a_loss.backward()
            self.opt_a.step()
            with torch.no_grad():
                for net, tgt in [(self.actor, self.actor_t)] + list(zip(self.critics, self.critics_t)):
                    for p, pt in zip(net[0] + net[1], tgt[0] + tgt[1]):
                        pt.lerp_(p, cfg.tau)


def _fill(agent: TD3Ensemble, n: int, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    S, od, ad = agent.S, agent.obs_dim, agent.act_dim
    for _ in range(n):
        agent.replay.add(torch.randn(S, od, generator=g), torch.rand(S, ad, generator=g) * 2 - 1,
                         torch.randn(S, generator=g), torch.randn(S, od, generator=g))


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_update_matches_autograd_reference(algo):
    cfg = config_for(algo, {"batch_size": "16", "actor_lr": "1e-3"})
    agent = TD3Ensemble(7, 5, cfg, seeds=[3, 4])
    _fill(agent, 40)
    refs = [_RefTD3(agent, s) for s in range(2)]
    noise_all = agent.draw_episode_noise(6)
    for t in range(6):
        u = noise_all["sample"][t]
        batch = agent.replay.sample(u)
        tn = noise_all.get("target")
        agent.update(u, None if tn is None else tn[t])
        for s, ref in enumerate(refs):
            ref.update(batch[s], None if tn is None else tn[t, s])
    for s, ref in enumerate(refs):
        for net, mine, e in [(ref.actor, agent.actor, s), (ref.actor_t, agent.actor_target, s)] + [
            (ref.critics[k], agent.critic, s * cfg.n_critics + k) for k in range(cfg.n_critics)] + [
            (ref.critics_t[k], agent.critic_target, s * cfg.n_critics + k) for k in range(cfg.n_critics)]:
            for p, W in zip(net[0] + net[1], [w[e] for w in mine.W] + [b[e] for b in mine.b]):
                torch.testing.assert_close(W, p.detach(), rtol=1e-4, atol=1e-5)


# --- ensemble == independent seeds -----------------------------------------------------------------------------------


def test_ensemble_equals_independent_single_seed_runs():
    from risjam.systems.training import LoopState, run_episode
    from risjam.scenario import load_scenario
    from risjam.sim.batch import BatchSim

    sc = load_scenario({"n_x": 2, "n_y": 2}).replace(horizon_s=3.0)  # 30 slots
    cfg = TD3Config.from_overrides({"batch_size": "32"})
    seeds = (0, 1, 2)

    def run(ss):
        sim = BatchSim(sc)
        agent = TD3Ensemble(sim.obs_dim, sim.action_dim, cfg, ss)
        st = LoopState()
        rows = [r for e in (1, 2, 3) for r in run_episode(agent, sim, e, sc.n_steps, 20, st)]
        return agent, rows

    ens, ens_rows = run(seeds)
    assert ens.n_updates == 3 * 30 - 20
    for i, s in enumerate(seeds):
        single, rows = run((s,))
        for name in ("actor", "critic", "actor_target", "critic_target"):
            a = getattr(ens, name).flat.view(ens.S, -1)[i]
            assert torch.equal(a, getattr(single, name).flat), name  # bit-identical (same machine; see member_rows)
        assert [r["episode_reward"] for r in rows] == [r["episode_reward"] for r in ens_rows if r["seed"] == s]


@pytest.mark.parametrize("var", [0.2, 1.0])
def test_target_policy_smoothing_noise_is_clipped(var):
    """TD3's target-policy smoothing noise clip(eps, -c, c), eps ~ N(0, sigma^2) (Sec. IV-C), as drawn for training:
    never beyond c = target_noise_clip, and exactly +-c with probability 2 Phi(-c / sigma) (a clamp, not a
    rescale or a redraw); inside (-c, c) it is the normal's scale."""
    from scipy.stats import norm, truncnorm

    cfg = config_for("td3", {"batch_size": "64", "target_noise_var": str(var)})
    noise = TD3Ensemble(3, 4, cfg, seeds=[0, 1]).draw_episode_noise(200)["target"].numpy().ravel()
    c, sigma = cfg.target_noise_clip, cfg.target_std
    assert c == 0.5 and sigma == pytest.approx(math.sqrt(var))
    assert np.abs(noise).max() <= c
    at_clip = np.isclose(np.abs(noise), c, rtol=0, atol=1e-7)
    p = 2 * norm.cdf(-c / sigma)
    assert abs(at_clip.mean() - p) < 5 * math.sqrt(p * (1 - p) / noise.size)  # 102 400 draws
    inner = noise[~at_clip]
    assert inner.std() == pytest.approx(truncnorm(-c / sigma, c / sigma, scale=sigma).std(), rel=0.02)


@pytest.mark.parametrize("lam", [0.0, 0.05])
def test_actor_gradient_with_pre_activation_penalty_matches_autograd(lam):
    """The hand-written actor backward of one update, with the rlkit penalty lam * mean_i ||x_i||^2 on the pre-tanh
    outputs x (``pre_activation_weight``), equals autograd of -mean_i Q_1(s_i, tanh x_i) + that penalty."""
    cfg = config_for("ddpg", {"batch_size": "16", "pre_activation_weight": str(lam)})  # policy delay 1: actor steps
    agent = TD3Ensemble(7, 5, cfg, seeds=[3, 4])
    _fill(agent, 40)
    agent.actor.b[-1].add_(2.0)  # push the outputs towards saturation so that the penalty matters
    actor_before = [(W.clone(), b.clone()) for W, b in zip(agent.actor.W, agent.actor.b)]
    u = agent.draw_episode_noise(1)["sample"][0]
    batch = agent.replay.sample(u)
    agent.update(u, None)  # critic step, then the actor's gradient (left in agent.actor.grad) and its step
    for s in range(2):
        obs = batch[s, :, :7]
        Ws = [W[s].clone().requires_grad_() for W, _ in actor_before]
        bs = [b[s].clone().requires_grad_() for _, b in actor_before]
        h = obs
        for i, (W, b) in enumerate(zip(Ws, bs)):
            h = h @ W + b
            if i < len(Ws) - 1:
                h = torch.relu(h)
        x = h
        q_in = torch.cat([obs, torch.tanh(x)], 1)
        q = q_in
        for i, (W, b) in enumerate(zip(agent.critic.W, agent.critic.b)):  # critic 1 of seed s (after its step)
            q = q @ W[s] + b[s]
            if i < len(agent.critic.W) - 1:
                q = torch.relu(q)
        loss = -q.mean() + lam * (x ** 2).sum(dim=1).mean()
        loss.backward()
        for i in range(len(Ws)):
            torch.testing.assert_close(agent.actor.gW[i][s], Ws[i].grad, rtol=1e-4, atol=1e-6)
            torch.testing.assert_close(agent.actor.gb[i][s], bs[i].grad, rtol=1e-4, atol=1e-6)
