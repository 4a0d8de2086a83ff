"""Small-alphabet pixels packed several to a byte, for the replay memory.

A pixel that takes one of ``levels`` values (3 for a belief crop: unknown, free, occupied; 6 for
the global map; 5 for the frontier field) needs ``log2(levels)`` bits, not 8. :func:`pack_levels`
writes ``k = digits_per_byte(levels)`` pixels into one byte as the base-``levels`` number
``sum_i v_i * levels**i`` (``levels**k <= 256``): 5 belief pixels a byte (1.6 bits each, where a
2-bit code takes 2), 3 global-map or field pixels a byte (2.67 bits, where 4-bit nibbles take 4).
:func:`unpack_levels` reads them back through a ``[256, k]`` table, one gather per byte.
"""

import functools

import torch


def digits_per_byte(levels: int) -> int:
    """The most base-``levels`` digits one byte holds: the largest ``k`` with
    ``levels**k <= 256`` (8 for 2 levels, 5 for 3, 3 for 5 or 6, 1 above 16)."""
    if not 2 <= levels <= 256:
        raise ValueError(f"levels must be in [2, 256], got {levels}")
    k = 1
    while levels ** (k + 1) <= 256:
        k += 1
    return k


def packed_size(count: int, levels: int) -> int:
    """Bytes :func:`pack_levels` writes for ``count`` pixels of ``levels`` values."""
    return -(-count // digits_per_byte(levels))


def pack_levels(values: torch.Tensor, levels: int) -> torch.Tensor:
    """``[*, P]`` uint8 values in ``[0, levels)`` -> ``[*, packed_size(P, levels)]`` uint8.

    The last byte is padded with zero digits. Values outside ``[0, levels)`` are not checked
    here (the caller checks its observation's range once per batch).
    """
    k = digits_per_byte(levels)
    count = values.shape[-1]
    pad = packed_size(count, levels) * k - count
    if pad:
        values = torch.nn.functional.pad(values, (0, pad))
    digits = values.reshape(*values.shape[:-1], -1, k).to(torch.int32)
    weights = levels ** torch.arange(k, dtype=torch.int32, device=values.device)
    return (digits * weights).sum(-1).to(torch.uint8)


@functools.cache
def _digit_table(levels: int, device: torch.device) -> torch.Tensor:
    """``[256, k]`` uint8: the base-``levels`` digits of every byte, lowest first."""
    k = digits_per_byte(levels)
    byte = torch.arange(256, dtype=torch.int32)
    weights = levels ** torch.arange(k, dtype=torch.int32)
    return ((byte[:, None] // weights) % levels).to(torch.uint8).to(device)


def unpack_levels(packed: torch.Tensor, levels: int, count: int) -> torch.Tensor:
    """``[*, packed_size(count, levels)]`` uint8 from :func:`pack_levels` -> ``[*, count]``
    uint8 values."""
    table = _digit_table(levels, packed.device)
    digits = table.index_select(0, packed.reshape(-1).to(torch.int32))
    return digits.reshape(*packed.shape[:-1], -1)[..., :count]
