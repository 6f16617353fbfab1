"""The mask tracker's optical flow is a function of its inputs only (cache semantics: the
same stage key must give the same artifact, whatever the thread ran before)."""

import numpy as np

from howtransfer.contact.tracking import _flow_step


def test_flow_does_not_depend_on_what_was_computed_before():
    rng = np.random.default_rng(0)
    a = (rng.random((60, 80)) * 255).astype(np.uint8)
    b = np.roll(a, 2, axis=1)
    roi = (0, 0, 80, 60)
    first = _flow_step(a, b, roi, 96).copy()
    for shape in [(37, 91), (120, 96), (50, 64)]:  # other ROI sizes in between, as other demos would
        x = (rng.random(shape) * 255).astype(np.uint8)
        _flow_step(x, np.roll(x, 1, axis=0), (0, 0, shape[1], shape[0]), 96)
    np.testing.assert_array_equal(_flow_step(a, b, roi, 96), first)
