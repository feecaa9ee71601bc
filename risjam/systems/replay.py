"""Preallocated experience replay memory R (Sec. IV-B), one buffer per ensemble member, stored as one tensor.

Row layout ``[s_t | a_t | r_t | s_{t+1}]`` (float32) in storage (S, capacity, 2*obs_dim + act_dim + 1): adding one
transition per member is one copy, and sampling a mini-batch for every member is one ``index_select``.  With
``with_done`` (the learner's ``terminal`` option) a last column ``d_{t+1}`` (1.0 iff s_{t+1} is terminal) follows; the
paper's learner has no terminal states and keeps the narrower rows (so its checkpoints are unchanged).  Sampling is
uniform with replacement over the filled part, as in Stable-Baselines3; the indices come from per-member uniforms
(drawn from each member's own generator), so member s's samples do not depend on the other members.
"""

from __future__ import annotations

from typing import Any, Mapping

import torch


class StackedReplay:
    def __init__(self, n_members: int, capacity: int, obs_dim: int, act_dim: int, with_done: bool = False) -> None:
        self.S, self.capacity, self.obs_dim, self.act_dim = n_members, capacity, obs_dim, act_dim
        self.with_done = with_done
        self.width = 2 * obs_dim + act_dim + 1 + int(with_done)
        self.storage = torch.zeros(n_members, capacity, self.width)
        self._flat = self.storage.view(n_members * capacity, self.width)
        self._offsets = (torch.arange(n_members) * capacity).unsqueeze(1)
        self.pos = 0  # next row to write (ring buffer)
        self.size = 0

    def add(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor, next_obs: torch.Tensor,
            done: bool | torch.Tensor = False) -> None:
        """One transition per member: obs, next_obs (S, obs_dim), action (S, act_dim), reward (S,); ``done``: next_obs
        is terminal, for every member (a bool) or per member (S,) (stored only ``with_done``)."""
        row = self.storage[:, self.pos]
        od, ad = self.obs_dim, self.act_dim
        row[:, :od] = obs
        row[:, od : od + ad] = action
        row[:, od + ad] = reward
        row[:, od + ad + 1 : 2 * od + ad + 1] = next_obs
        if self.with_done:
            row[:, -1] = done if isinstance(done, torch.Tensor) else float(done)
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, u: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
        """u (S, batch) uniforms in [0, 1) (float64) -> rows (S, batch, width), index floor(u * size) per member.

        One gather for all members; ``out`` (S, batch, width), if given, receives the rows (no allocation).
        """
        idx = (u * self.size).long().clamp_(max=self.size - 1).add_(self._offsets)
        if out is None:
            out = torch.empty(self.S, u.shape[1], self.width)
        torch.index_select(self._flat, 0, idx.view(-1), out=out.view(-1, self.width))
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"storage": self.storage[:, : self.size].clone(), "pos": self.pos, "size": self.size,
                "capacity": self.capacity}

    def load_state_dict(self, st: Mapping[str, Any]) -> None:
        if st["capacity"] != self.capacity or st["storage"].shape[2] != self.width:
            raise ValueError("replay checkpoint does not match this buffer's capacity/width")
        self.size, self.pos = int(st["size"]), int(st["pos"])
        self.storage.zero_()
        self.storage[:, : self.size].copy_(st["storage"])
