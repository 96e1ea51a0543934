"""server.db.rows.sample_columns: the one-pass check of all-finite float columns gives the same
answers as the per-value checks it skips (messages, None kept for the database, numbers from
NumPy scalars and text refused or converted alike)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rollrace.bench.ingest import synthetic_lap
from server.db.rows import sample_columns
from server.errors import InvalidInput


def _cols():
    return synthetic_lap(1, n=50, wheel_loads=False)[1]


def test_finite_float_columns_come_back_as_the_same_floats():
    cols = _cols()
    out, n = sample_columns(cols)
    assert n == 50 and out["v"] == cols["v"] and all(type(v) is float for v in out["x"])
    assert out["load_fr"] == [None] * 50  # wheel loads absent: NULL


@pytest.mark.parametrize("bad, message", [(math.nan, "non-finite"), (math.inf, "non-finite"),
                                          ("fast", "must be a number"), ([1.0], "must be a number")])
def test_one_bad_value_in_the_middle_is_refused_with_its_message(bad, message):
    cols = _cols()
    cols["ltr"][25] = bad
    with pytest.raises(InvalidInput, match=message):
        sample_columns(cols)


def test_none_is_left_for_the_database_and_numpy_scalars_are_numbers():
    cols = _cols()
    cols["v"][7] = None
    cols["x"] = [np.float32(v) for v in cols["x"]]
    out, _ = sample_columns(cols)
    assert out["v"][7] is None and out["v"][8] == cols["v"][8]
    assert out["x"] == pytest.approx([float(v) for v in cols["x"]]) and type(out["x"][0]) is float
