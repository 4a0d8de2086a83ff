"""``learn_step`` gives each sampled transition the priority ``|delta|`` of Double DQN."""

import copy

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Categorical
from torchrl.modules import QValueActor

from explore.agents.dqn import (
    demo_margin_loss,
    learn_step,
    make_buffer,
    make_loss,
    make_optimizer,
)
from explore.agents.qnet import QNetSettings, QNetwork
from explore.contract import OBSERVATION_KEY, PLANNER_ACTION_KEY

SHAPE = (2, 36, 36)  # one stacked frame and one global channel, the smallest the trunk takes
TINY = QNetSettings(channels=[4, 4, 4], hidden=16)
NUM = 48
LOSS = OmegaConf.create(
    {"loss_function": "l2", "gamma": 0.9, "target_update": "hard", "hard_update_interval": 1}
)
BUFFER = OmegaConf.create({"alpha": 0.6, "beta_init": 0.4, "capacity": 64, "batch_size": 16})


def transitions(generator: torch.Generator) -> TensorDict:
    """``[NUM]`` random transitions; some terminated, some truncated (done, not terminated)."""
    observation = torch.randint(0, 3, (2, NUM, *SHAPE), dtype=torch.uint8, generator=generator)
    terminated = torch.rand(NUM, 1, generator=generator) < 0.3
    truncated = ~terminated & (torch.rand(NUM, 1, generator=generator) < 0.3)
    return TensorDict(
        {
            OBSERVATION_KEY: observation[0],
            "action": torch.randint(0, 3, (NUM,), generator=generator),
            "next": {
                OBSERVATION_KEY: observation[1],
                "reward": torch.randn(NUM, 1, generator=generator),
                "terminated": terminated,
                "done": terminated | truncated,
            },
        },
        batch_size=[NUM],
    )


def q_actor(net: QNetwork) -> QValueActor:
    return QValueActor(
        TensorDictModule(net, in_keys=[OBSERVATION_KEY], out_keys=["action_value"]),
        in_keys=["action_value"],
        spec=Categorical(3),
    )


def test_learn_step_writes_the_absolute_double_dqn_td_error_as_priority():
    torch.manual_seed(0)
    online, other = (QNetwork(SHAPE[0], settings=TINY, input_size=SHAPE[-1]) for _ in range(2))
    loss, _ = make_loss(LOSS, q_actor(online))
    # a target network other than the online one, so that Double DQN's split shows
    loss.target_value_network_params.data.update_(TensorDict.from_module(q_actor(other)).data)
    buffer = make_buffer(BUFFER, SHAPE, num_frames=1)
    data = transitions(torch.Generator().manual_seed(1))
    buffer.extend(data)
    sampled = []  # what learn_step draws, to know which indices it updates
    draw = buffer.sample

    def recorded_sample():
        sampled.append(draw())
        return sampled[-1]

    buffer.sample = recorded_sample
    online_before = copy.deepcopy(online)

    optimizer = make_optimizer(OmegaConf.create({"lr": 1e-2, "eps": 1e-8}), loss)
    buffer.set_rng(torch.Generator().manual_seed(0))  # else the sampler draws from numpy's
    figures = learn_step(buffer, loss, optimizer, max_grad_norm=10.0)

    index = sampled[0]["index"]
    batch = data[index]
    with torch.no_grad():
        q_taken = online_before(batch[OBSERVATION_KEY]).gather(1, batch["action"][:, None])[:, 0]
        next_online = online_before(batch["next", OBSERVATION_KEY])
        next_target = other(batch["next", OBSERVATION_KEY])
    next_action = next_online.argmax(1)  # chosen by the online network ...
    next_value = next_target.gather(1, next_action[:, None])[:, 0]  # ... valued by the target
    # truncated transitions bootstrap too: only termination ends the return
    not_terminated = (~batch["next", "terminated"][:, 0]).float()
    target = batch["next", "reward"][:, 0] + LOSS.gamma * not_terminated * next_value
    delta = target - q_taken

    sampler = buffer.sampler
    written = torch.as_tensor(sampler._sum_tree[index])  # the tree holds (p + eps) ** alpha
    expected = (delta.abs() + sampler._eps) ** sampler.alpha
    torch.testing.assert_close(written, expected, rtol=1e-5, atol=1e-7)
    assert abs(figures["td_error"] - delta.abs().mean().item()) < 1e-5
    assert abs(figures["q_taken"] - q_taken.mean().item()) < 1e-5  # before the step
    # the check tells Double DQN from plain DQN and terminated from truncated transitions
    assert (next_target.argmax(1) != next_action).any()
    assert batch["next", "terminated"].any()
    assert (batch["next", "done"] & ~batch["next", "terminated"]).any()


def test_the_margin_loss_reads_the_online_values_of_dqn_loss_own_pass():
    torch.manual_seed(0)
    net = QNetwork(SHAPE[0], settings=TINY, input_size=SHAPE[-1])
    loss, _ = make_loss(LOSS, q_actor(net))
    data = transitions(torch.Generator().manual_seed(2))
    data.set(PLANNER_ACTION_KEY, torch.randint(0, 3, (NUM,)))
    buffer = make_buffer(BUFFER, SHAPE, num_frames=1)
    buffer.extend(data)
    sampled = []
    draw = buffer.sample
    buffer.sample = lambda: sampled.append(draw()) or sampled[-1]
    before = copy.deepcopy(net)
    optimizer = make_optimizer(OmegaConf.create({"lr": 1e-2, "eps": 1e-8}), loss)
    figures = learn_step(buffer, loss, optimizer, 10.0, demo=(PLANNER_ACTION_KEY, 1.0, 0.8))
    batch = data[sampled[0]["index"]]
    with torch.no_grad():
        values = before(batch[OBSERVATION_KEY])
    want = demo_margin_loss(values, batch[PLANNER_ACTION_KEY], 0.8)
    assert figures["demo_margin_loss"] == pytest.approx(want.item(), rel=1e-5)
