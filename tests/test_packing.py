"""Replay pixels packed several to a byte come back exactly, in the bytes promised."""

import pytest
import torch

from explore.agents.packing import digits_per_byte, pack_levels, packed_size, unpack_levels


@pytest.mark.parametrize(("levels", "digits"), [(2, 8), (3, 5), (4, 4), (5, 3), (6, 3), (16, 2)])
def test_digits_per_byte_is_the_most_that_fit(levels: int, digits: int) -> None:
    assert digits_per_byte(levels) == digits
    assert levels**digits <= 256 < levels ** (digits + 1)


@pytest.mark.parametrize("levels", [2, 3, 5, 6, 7, 16, 200])
@pytest.mark.parametrize("count", [1, 4096, 4099])
def test_round_trip_is_exact_for_every_value(levels: int, count: int) -> None:
    generator = torch.Generator().manual_seed(levels * count)
    values = torch.randint(levels, (3, 2, count), generator=generator, dtype=torch.uint8)
    values[0, 0, : min(count, levels)] = torch.arange(min(count, levels), dtype=torch.uint8)
    packed = pack_levels(values, levels)
    assert packed.dtype == torch.uint8
    assert packed.shape == (3, 2, packed_size(count, levels))
    assert torch.equal(unpack_levels(packed, levels, count), values)


def test_a_belief_crop_takes_under_two_bits_a_pixel() -> None:
    """3-valued pixels: 5 to a byte, so a 64 x 64 crop takes 820 bytes (2-bit codes: 1024)."""
    assert packed_size(64 * 64, 3) == 820


def test_bad_levels_are_refused() -> None:
    with pytest.raises(ValueError, match="levels"):
        digits_per_byte(1)
