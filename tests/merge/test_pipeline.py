"""merge.pipeline.warp_field: region quality carried onto a canvas."""

import numpy as np
import pytest

from mapping import GridSpec, MapValueError, Pose2
from merge import warp_field


def test_warp_field_keeps_values_and_nan_and_marks_outside_nan():
    values = np.array([[0.2, np.nan], [0.7, 1.0]], np.float32)
    out = warp_field(values, GridSpec((2, 2), 1.0), GridSpec((2, 3), 1.0), Pose2(1.0, 0.0, 0.0))
    np.testing.assert_allclose(out, [[np.nan, 0.2, np.nan], [np.nan, 0.7, 1.0]], rtol=1e-6)
    assert out.dtype == np.float32
    with pytest.raises(MapValueError, match="at least as fine"):
        warp_field(values, GridSpec((2, 2), 1.0), GridSpec((1, 1), 2.0))
