"""core.unique: np.unique's results for integer arrays, by one sort."""

import numpy as np
import pytest

from core.unique import isin, unique, unique_rows

FLAGS = [dict(return_index=i, return_inverse=v, return_counts=c) for i in (False, True)
         for v in (False, True) for c in (False, True)]


def _same(a, b):
    a = a if isinstance(a, tuple) else (a,)
    b = b if isinstance(b, tuple) else (b,)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.dtype == y.dtype and x.shape == y.shape
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f")


@pytest.mark.parametrize("flags", FLAGS)
@pytest.mark.parametrize("case", ["dups", "wide", "int32", "bool", "2d", "empty", "one", "negative"])
def test_unique_returns_what_numpy_returns(case, flags):
    rng = np.random.default_rng(7)
    x = {"dups": rng.integers(0, 50, 3000), "wide": rng.integers(-2**62, 2**62, 2000),
         "int32": rng.integers(0, 9, 500).astype(np.int32), "bool": rng.random(100) < 0.3,
         "2d": rng.integers(0, 20, (40, 7)), "empty": np.zeros(0, np.int64), "one": np.array([5]),
         "negative": rng.integers(-30, 30, 800)}[case]
    _same(unique(x, **flags), np.unique(x, **flags))


@pytest.mark.parametrize("flags", FLAGS)
@pytest.mark.parametrize("case", ["small", "packed_wide", "negative", "too_wide", "one_column", "int32"])
def test_unique_rows_returns_what_numpy_returns(case, flags):
    rng = np.random.default_rng(8)
    r = {"small": rng.integers(0, 6, (2000, 3)), "packed_wide": rng.integers(0, 2**20, (3000, 3)),
         "negative": rng.integers(-4, 4, (500, 2)), "too_wide": rng.integers(0, 2**40, (300, 2)),
         "one_column": rng.integers(0, 9, (100, 1)), "int32": rng.integers(0, 7, (400, 4)).astype(np.int32)}[case]
    r = np.concatenate([r, r[:50]])
    _same(unique_rows(r, **flags), np.unique(r, axis=0, **flags))


def test_float_input_goes_to_numpy():
    x = np.array([2.0, np.nan, 1.0, 2.0, np.nan])
    _same(unique(x, return_counts=True), np.unique(x, return_counts=True))
    rows = np.array([[0.5, 1.0], [0.5, 1.0], [0.0, 2.0]])
    _same(unique_rows(rows, return_inverse=True), np.unique(rows, axis=0, return_inverse=True))


@pytest.mark.parametrize("case", ["wide", "small", "2d", "empty_test", "empty_values", "mixed_int", "negative",
                                  "unsigned_vs_signed"])
def test_isin_returns_what_numpy_returns(case):
    rng = np.random.default_rng(9)
    a, b = {"wide": (rng.integers(0, 2**40, 3000), rng.integers(0, 2**40, 1000)),
            "small": (rng.integers(0, 50, 800), rng.integers(0, 50, 20)),
            "2d": (rng.integers(0, 30, (40, 7)), rng.integers(0, 30, (3, 5))),
            "empty_test": (rng.integers(0, 9, 10), np.zeros(0, np.int64)),
            "empty_values": (np.zeros((0, 3), np.int64), rng.integers(0, 9, 10)),
            "mixed_int": (rng.integers(0, 99, 500).astype(np.int32), rng.integers(0, 99, 60)),
            "negative": (rng.integers(-2**50, 2**50, 400), rng.integers(-2**50, 2**50, 400)),
            "unsigned_vs_signed": (np.array([2**63 + 1, 2**63, 5], np.uint64), np.array([2**62, 5], np.int64))}[case]
    if case in ("wide", "negative"):
        b = np.concatenate([b, a[::7]])  # some hits among the wide values
    got = isin(a, b)
    want = np.isin(a, b)
    assert got.dtype == want.dtype and got.shape == want.shape and np.array_equal(got, want)
    assert case in ("empty_test", "empty_values") or got.any()
