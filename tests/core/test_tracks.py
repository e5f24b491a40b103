"""The JSON diagnostics' numbers: missing values as None, rounding as asked."""

from __future__ import annotations

import numpy as np

from artraj.core.tracks import json_number


def test_json_number_none_for_missing_and_rounds_as_asked():
    assert [json_number(x) for x in (None, float("nan"), np.inf, -np.inf)] == [None] * 4
    assert json_number(np.float32(1.5)) == 1.5 and isinstance(json_number(np.float64(2.0)), float)
    assert json_number(1.23456789, sig=6) == 1.23457  # significant digits (the limb stage's)
    assert json_number(1234.56789, decimals=2) == 1234.57  # decimal places (the root stage's)
    assert json_number(0.000123456789, sig=3, decimals=5) == 0.00012  # both: digits first, then places
