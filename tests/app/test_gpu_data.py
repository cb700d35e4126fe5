"""What the preview renderer uploads: the lighting coefficients' slots and the packed terms (no GPU)."""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.app.preview.gpu_data import CHUNK_TERMS, coefficient_slots, pack_terms
from dualstage.processing.errors import InputError
from dualstage.processing.preview_transport import PreviewTransport


def mallat(size: int, h: int, kind: int, i: int, j: int) -> int:
    """Flat Mallat index of detail ``kind`` (0 horizontal, 1 vertical, 2 diagonal) at position (i, j) of the
    level whose blocks are h x h."""
    row, col = [(i, j + h), (i + h, j), (i + h, j + h)][kind]
    return row * size + col


@pytest.mark.parametrize("size", [1, 2, 8, 64])
def test_slots_are_a_permutation_by_level_in_morton_order(size) -> None:
    slots = coefficient_slots(size)
    np.testing.assert_array_equal(np.sort(slots), np.arange(size * size))
    assert slots[0] == 0  # the scaling coefficient
    h = 1
    while h < size:
        for kind in range(3):
            for i in range(h):
                for j in range(h):
                    # Morton: bit b of j to bit 2b, bit b of i to bit 2b + 1
                    z = sum(((j >> b) & 1) << (2 * b) | ((i >> b) & 1) << (2 * b + 1) for b in range(8))
                    assert slots[mallat(size, h, kind, i, j)] == h * h + 3 * z + kind
        h *= 2


def test_a_bad_domain_is_refused() -> None:
    for size in (0, 3, 48, 32768):
        with pytest.raises(InputError, match="power of two"):
            coefficient_slots(size)


def test_packed_terms_hold_each_rows_terms_by_slot_in_chunks() -> None:
    rng = np.random.default_rng(7)
    size, counts = 16, np.array([0, 3, CHUNK_TERMS + 5, 1, 2 * CHUNK_TERMS])
    offsets = np.concatenate([[0], np.cumsum(counts)])
    index = np.concatenate([rng.choice(size * size, n, replace=False) for n in counts]).astype(np.uint32)
    values = rng.normal(size=(index.size, 3)).astype(np.float32)
    transport = PreviewTransport(
        rows=1, cols=counts.size, size=size, offsets=offsets, index=index, values=values
    )
    packed = pack_terms(transport)
    slots = coefficient_slots(size)
    chunk_counts = np.diff(packed.chunk_offsets)
    np.testing.assert_array_equal(chunk_counts, -(-counts // CHUNK_TERMS))
    for m in range(counts.size):
        chunks = packed.chunks[packed.chunk_offsets[m] : packed.chunk_offsets[m + 1]]
        assert np.all(chunks[:, 1] - chunks[:, 0] <= CHUNK_TERMS)
        got = packed.terms[offsets[m] : offsets[m + 1]]
        if counts[m]:
            assert chunks[0, 0] == offsets[m] and chunks[-1, 1] == offsets[m + 1]
        assert np.all(np.diff(got[:, 0].astype(np.int64)) > 0)  # up by slot
        want = slots[index[offsets[m] : offsets[m + 1]]]
        order = np.argsort(want)
        np.testing.assert_array_equal(got[:, 0], want[order])
        np.testing.assert_array_equal(got[:, 1:].view(np.float32), values[offsets[m] : offsets[m + 1]][order])
