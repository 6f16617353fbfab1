import numpy as np
import pytest

from howtransfer.contact import rle


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_round_trip(seed):
    rng = np.random.default_rng(seed)
    m = rng.random((37, 53)) > 0.6
    counts = rle.encode(m)
    assert sum(counts) == m.size
    assert rle.area(counts) == m.sum()
    np.testing.assert_array_equal(rle.decode(counts, m.shape), m)


def test_coco_order_and_edges():
    m = np.zeros((2, 3), bool)
    m[1, 0] = True  # column-major: [0,1, 0,0, 0,0]
    assert rle.encode(m) == [1, 1, 4]
    full = np.ones((2, 2), bool)
    assert rle.encode(full) == [0, 4]
    np.testing.assert_array_equal(rle.decode([0, 4], (2, 2)), full)


def test_decode_rejects_wrong_size():
    with pytest.raises(ValueError, match="expected 6"):
        rle.decode([1, 1], (2, 3))
