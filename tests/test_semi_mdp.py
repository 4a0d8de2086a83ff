"""n-step transitions over decisions of varying length: the reward is discounted by the env
steps before each decision, the length adds up, and no transition spans two episodes."""

import pytest
import torch
from tensordict import TensorDict

from explore.contract import DECISION_STEPS_KEY
from explore.training.semi_mdp import SemiMarkovNStep

GAMMA = 0.9


def decisions(rewards, steps, dones) -> TensorDict:
    """One row of decisions ``[1, T]``: observation ``t`` (``obs``) and next ``t + 1``."""
    count = len(rewards)
    return TensorDict(
        {
            "obs": torch.arange(count, dtype=torch.float32)[:, None],
            "next": {
                "obs": torch.arange(1, count + 1, dtype=torch.float32)[:, None],
                "reward": torch.tensor(rewards, dtype=torch.float32)[:, None],
                DECISION_STEPS_KEY: torch.tensor(steps)[:, None],
                "done": torch.tensor(dones)[:, None],
            },
        },
        batch_size=[count],
    )[None]


def test_three_decisions_chain_into_one_discounted_transition() -> None:
    chain = SemiMarkovNStep(3, GAMMA)
    out = chain(decisions([1.0, 2.0, 4.0, 8.0], [2, 1, 3, 1], [False] * 4))
    assert out.shape == (2,)
    first = out[0]
    assert first["obs"].item() == 0 and first["next", "obs"].item() == 3
    assert first["next", "reward"].item() == pytest.approx(1 + GAMMA**2 * 2 + GAMMA**3 * 4)
    assert first["next", DECISION_STEPS_KEY].item() == 6
    assert out[1]["next", "reward"].item() == pytest.approx(2 + GAMMA * 4 + GAMMA**4 * 8)


def test_an_episode_end_flushes_the_row_and_the_next_batch_carries_on() -> None:
    chain = SemiMarkovNStep(3, GAMMA)
    assert chain(decisions([1.0], [1], [False])) is None  # one decision pending
    out = chain(decisions([2.0, 4.0, 8.0], [1, 1, 1], [False, True, False]))
    # the pending decision and the first two here end the episode: three transitions end there
    assert [int(o["obs"].item()) for o in out] == [0, 0, 1]
    assert out[0]["next", "reward"].item() == pytest.approx(1 + GAMMA * 2 + GAMMA**2 * 4)
    assert out[1]["next", "reward"].item() == pytest.approx(2 + GAMMA * 4)
    assert out[2]["next", "reward"].item() == pytest.approx(4)
    assert all(bool(o["next", "done"].item()) for o in out)
    assert chain(decisions([1.0], [1], [False])) is None  # 8.0 and this one start afresh


def test_one_step_gives_the_transitions_as_they_come() -> None:
    batch = decisions([1.0, 2.0], [3, 4], [False, False])
    assert torch.equal(
        SemiMarkovNStep(1, GAMMA)(batch)["next", "reward"], batch[0]["next", "reward"]
    )
