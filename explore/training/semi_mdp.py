"""n-step returns over decisions that last a varying number of env steps (a semi-MDP).

A transition of :class:`~explore.envs.goal_env.GoalExplorerEnv` already carries its reward
discounted within the decision (``sum_j gamma^j r_j`` over its ``k`` env steps) and its length
``decision_steps = k``; ``DQNLoss`` bootstraps with ``gamma ** decision_steps``. Chaining ``n``
decisions of one row gives the n-step transition: the first decision's observation and action,
the reward ``R_1 + gamma^(k_1) R_2 + ... + gamma^(k_1 + ... + k_{n-1}) R_n``, the length
``k_1 + ... + k_n`` and the last decision's ``next`` entries; the same loss then gives the
n-step target. TorchRL's ``MultiStepTransform`` discounts by a fixed ``gamma`` per transition,
which is not this.
"""

from collections import deque

import torch
from tensordict import TensorDictBase

from explore.contract import DECISION_STEPS_KEY


class SemiMarkovNStep:
    """Turn batches of decisions ``[B, T]`` (a collector's, rows along ``B``, time along ``T``)
    into n-step transitions, carrying each row's last ``n - 1`` decisions over to the next
    batch.

    Args:
        n: decisions chained per transition (1: the transitions as they come).
        gamma: the per-env-step discount of the env's rewards.

    Each call returns the transitions completed by the batch, ``[N]``: one per decision that
    has ``n`` decisions after it in its episode (itself included), and, at the end of an
    episode, one for each of the episode's last ``n - 1`` decisions, chained up to that end.
    """

    def __init__(self, n: int, gamma: float) -> None:
        if n < 1:
            raise ValueError(f"n must be at least 1, got {n}")
        self.n, self.gamma = n, gamma
        self._pending: dict[int, deque] = {}

    def _chained(self, window: list[TensorDictBase]) -> TensorDictBase:
        """The n-step transition from ``window[0]`` through ``window[-1]`` (decisions of one
        row, in order)."""
        out = window[0].clone()
        reward = torch.zeros_like(out.get(("next", "reward")), dtype=torch.float64)
        steps = torch.zeros_like(out.get(("next", DECISION_STEPS_KEY)))
        for decision in window:
            discount = self.gamma ** steps.to(torch.float64)
            reward += discount * decision.get(("next", "reward")).to(torch.float64)
            steps = steps + decision.get(("next", DECISION_STEPS_KEY))
        out.set("next", window[-1].get("next").clone())
        out.set(("next", "reward"), reward.to(out.get(("next", "reward")).dtype))
        out.set(("next", DECISION_STEPS_KEY), steps)
        return out

    def __call__(self, batch: TensorDictBase) -> TensorDictBase | None:
        """The n-step transitions that ``batch`` ``[B, T]`` completes (None: none yet)."""
        if self.n == 1:
            return batch.reshape(-1)
        done = []
        rows, steps = batch.shape
        for b in range(rows):
            window = self._pending.setdefault(b, deque())
            for t in range(steps):
                decision = batch[b, t]
                window.append(decision)
                if bool(decision.get(("next", "done")).any()):
                    while window:
                        done.append(self._chained(list(window)))
                        window.popleft()
                elif len(window) == self.n:
                    done.append(self._chained(list(window)))
                    window.popleft()
        if not done:
            return None
        return torch.stack(done)
