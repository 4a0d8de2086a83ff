"""The replay's fast paths give what their references give, over real rollouts: the numba
rebuild the torch transform's stacks, the row gather ``LazyTensorStorage.get``'s rows."""

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage
from torchrl.data.postprocs import MultiStep

from explore.agents.packing import digits_per_byte, pack_levels, unpack_levels
from explore.agents.replay import (
    CompactTransitions,
    RowGatherStorage,
    _unpacker,
    unpack_table,
)
from explore.bench import HINT_OVERRIDES
from explore.contract import OBSERVATION_KEY
from explore.pipeline import make_env, make_maps, planner_hint_channel

ROOT = Path(__file__).resolve().parents[1]
STACKS = (OBSERVATION_KEY, ("next", OBSERVATION_KEY))


def rollout(*overrides: str) -> tuple[TensorDictBase, int | None]:
    """``[4, 30]`` steps of random actions over 15-step episodes (so partial resets), and the
    observation's planner-hint channel."""
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose(
            config_name="smoke", overrides=["env.num_envs=4", "env.max_steps=15", *overrides]
        )
    env = make_env(cfg.env, make_maps(cfg.env), seed=0)
    torch.manual_seed(0)
    data = env.rollout(30, break_when_any_done=False)
    assert data["next", "done"].any(), "no episode ended: no partial reset was exercised"
    return data, planner_hint_channel(cfg.env)


def both_kernels(data: TensorDictBase, **kwargs) -> list[TensorDictBase]:
    """``data`` packed once and rebuilt by the torch reference and by the numba kernels."""
    shape = tuple(data[OBSERVATION_KEY].shape[-3:])
    packed = CompactTransitions(shape, kernel="torch", **kwargs).inv(data.clone())
    return [
        CompactTransitions(shape, kernel=kernel, **kwargs)(packed.clone())
        for kernel in ("torch", "numba")
    ]


def assert_same_stacks(reference: TensorDictBase, fast: TensorDictBase, truth: TensorDictBase):
    assert set(fast.keys(True, True)) == set(reference.keys(True, True))
    for key in STACKS:
        assert torch.equal(fast[key], reference[key]), key
        assert torch.equal(fast[key], truth[key]), key
        per_image = fast[key].flatten(0, -4)  # [N, C, H, W], a view
        assert per_image.is_contiguous(memory_format=torch.channels_last), key


@pytest.mark.parametrize(
    "overrides, split",
    [((), False), (tuple(HINT_OVERRIDES), False), (tuple(HINT_OVERRIDES), True)],
    ids=["global-map", "hint", "hint, transitions split among threads"],
)
def test_numba_rebuild_matches_torch_over_rollouts_with_partial_resets(request, overrides, split):
    data, hint = rollout(*overrides)
    if split:
        request.getfixturevalue("rows_in_threads")
    flat = data.reshape(-1)
    reference, fast = both_kernels(flat, hint_channel=hint)
    assert_same_stacks(reference, fast, flat)


def test_numba_rebuild_matches_torch_for_n_step_transitions(rows_in_threads):
    data, _ = rollout()
    n_step = MultiStep(gamma=0.9, n_steps=3)(data.clone()).reshape(-1)
    reference, fast = both_kernels(n_step, shifted_next=False)
    assert_same_stacks(reference, fast, n_step)


def test_numba_rebuild_keeps_a_batch_of_several_dimensions():
    data, hint = rollout(*HINT_OVERRIDES)
    reference, fast = both_kernels(data, hint_channel=hint)  # [4, 30] transitions
    assert fast[OBSERVATION_KEY].shape == data[OBSERVATION_KEY].shape
    assert_same_stacks(reference, fast, data)


@pytest.mark.parametrize("levels", [2, 3, 4, 5, 6, 16])
def test_unpack_table_holds_each_bytes_values_in_memory_order(levels):
    table = unpack_table(levels)
    digits = digits_per_byte(levels)
    assert table.shape == (256,) and table.dtype == np.uint64
    values = unpack_levels(torch.arange(256, dtype=torch.uint8)[:, None], levels, digits)
    assert torch.equal(torch.from_numpy(table.view("u1").reshape(256, 8)[:, :digits]), values)


@pytest.mark.parametrize("levels", [2, 3, 5, 6, 16])
@pytest.mark.parametrize("pixels", [64, 66])  # 66: a channel's last byte is partly padding
def test_unpack_kernel_writes_each_channel_in_channels_last_order(levels, pixels):
    generator = torch.Generator().manual_seed(levels)
    values = torch.randint(0, levels, (3, 2, pixels), dtype=torch.uint8, generator=generator)
    packed = pack_levels(values, levels).reshape(3, -1)  # each channel on its own bytes
    out = np.zeros((3, pixels, 4), dtype=np.uint8)  # channels 1 and 3 of 4 get the two channels
    _unpacker(digits_per_byte(levels))(packed.numpy(), unpack_table(levels), out, np.array([1, 3]))
    assert torch.equal(torch.from_numpy(out[:, :, [1, 3]]).movedim(-1, 1), values)
    assert not out[:, :, [0, 2]].any()


def test_kernel_auto_picks_numba_on_cpu_and_unknown_kernels_are_refused():
    assert CompactTransitions((5, 64, 64))._numba_for(torch.device("cpu"))
    assert CompactTransitions((5, 6, 6))._numba_for(torch.device("cpu"))  # 36 pixels
    assert not CompactTransitions((5, 64, 64), kernel="torch")._numba_for(torch.device("cpu"))
    with pytest.raises(ValueError, match="kernel must be"):
        CompactTransitions((5, 64, 64), kernel="cuda")


def test_values_beyond_a_channels_levels_are_refused_naming_the_channel():
    data, _ = rollout()
    shape = tuple(data[OBSERVATION_KEY].shape[-3:])
    with pytest.raises(ValueError, match="channel 4 .* holds value 5, but levels\\[4\\] = 5"):
        CompactTransitions(shape, levels=(3, 3, 3, 3, 5)).inv(data.reshape(-1).clone())


def test_row_gather_storage_gets_what_lazy_tensor_storage_gets():
    data, _ = rollout()
    flat = data.reshape(-1).exclude(("next", "observation"))
    fast, reference = RowGatherStorage(200), LazyTensorStorage(200)
    for storage in (fast, reference):
        storage.set(torch.arange(len(flat)), flat)
    rows = torch.tensor([3, 0, 3, len(flat) - 1])
    got, expected = fast.get(rows), reference.get(rows)
    assert set(got.keys(True, True)) == set(expected.keys(True, True))
    assert all(torch.equal(got[key], expected[key]) for key in expected.keys(True, True))
    assert torch.equal(fast.get(slice(0, 5))["action"], flat["action"][:5])  # other indices
    with pytest.raises(IndexError):
        fast.get(torch.tensor([len(flat)]))
