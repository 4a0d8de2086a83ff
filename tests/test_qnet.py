"""The Q-network: channels_last and the folded input scale compute what the plain net does."""

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir

from explore.agents.dqn import qnet_settings
from explore.agents.qnet import QNetSettings, QNetwork
from explore.config import validate_train_config  # also registers the train schema
from explore.contract import OCCUPIED

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "explore" / "policies" / "dqn_houseexpo.pt"
SHAPE = ("channels", "kernels", "strides", "hidden")


def plain_q_values(net: QNetwork, observation: torch.Tensor) -> torch.Tensor:
    """The network as written before channels_last and the fold: NCHW, ``x / OCCUPIED``."""
    x = observation.to(torch.float32) / OCCUPIED
    for conv in (layer for layer in net.trunk if isinstance(layer, torch.nn.Conv2d)):
        x = F.relu(F.conv2d(x, conv.weight.contiguous(), conv.bias, conv.stride))
    return net.advantage(x.flatten(1))


def observations(channels: int, batch: int = 32) -> torch.Tensor:
    generator = torch.Generator().manual_seed(0)
    return torch.randint(0, 3, (batch, channels, 64, 64), dtype=torch.uint8, generator=generator)


def test_folded_scale_is_exact_in_values_and_gradients():
    torch.manual_seed(0)
    net = QNetwork(5, settings=QNetSettings(hidden=64))
    obs = observations(5)
    unfolded = net.advantage(
        net.trunk(obs.contiguous(memory_format=torch.channels_last).float() / OCCUPIED)
    )
    folded = net(obs)
    assert torch.equal(folded, unfolded)
    weight = net.trunk[0].weight
    (grad_folded,) = torch.autograd.grad(folded.sum(), weight)
    (grad_unfolded,) = torch.autograd.grad(unfolded.sum(), weight)
    assert torch.equal(grad_folded, grad_unfolded)


def test_shipped_policy_loads_and_gives_the_plain_networks_q_values():
    state = torch.load(SHIPPED, weights_only=False)
    model = state["config"]["model"]
    net = QNetwork(7, settings=QNetSettings(**{k: model[k] for k in SHAPE}))
    prefix = "module.0.module."  # the QValueActor's TensorDictModule around the network
    net.load_state_dict({k.removeprefix(prefix): v for k, v in state["q_network"].items()})
    assert net.trunk[0].weight.is_contiguous(memory_format=torch.channels_last)
    obs = observations(7)
    with torch.no_grad():
        torch.testing.assert_close(net(obs), plain_q_values(net, obs), rtol=1e-5, atol=1e-5)
        assert torch.equal(net(obs).argmax(-1), plain_q_values(net, obs).argmax(-1))


def test_a_channels_last_input_gives_the_same_q_values_as_an_nchw_one():
    torch.manual_seed(0)
    net = QNetwork(7, settings=QNetSettings(hidden=64))
    obs = observations(7)
    with torch.no_grad():
        assert torch.equal(net(obs.contiguous(memory_format=torch.channels_last)), net(obs))
        assert net(obs[None]).shape == (1, 32, 3)  # leading batch dimensions


@pytest.mark.parametrize(
    ("group", "first"), [("qnet", (16, 4)), ("qnet_nature", (16, 8)), ("qnet_small", (8, 4))]
)
def test_model_configs_build_their_first_convolution(group, first):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"model={group}"])
    validate_train_config(cfg)
    net = QNetwork(5, settings=qnet_settings(cfg.model))
    channels, side = first
    assert net.trunk[0].weight.shape == (channels, 5, side, side)
    assert net.trunk[0].stride == (4, 4)
    obs = observations(5)
    with torch.no_grad():
        torch.testing.assert_close(net(obs), plain_q_values(net, obs), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(
    ("values", "named"),
    [
        ({"channels": [16, 0, 32]}, "channels"),
        ({"kernels": [4, 4]}, "kernels"),
        ({"hidden": 0}, "hidden"),
    ],
)
def test_impossible_shapes_are_refused_naming_the_setting(values, named):
    with pytest.raises(ValueError, match=named):
        QNetSettings(**values)
