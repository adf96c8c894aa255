"""The polynomial tools the proofs rest on, against dense evaluation."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from showctl.validate.polynomials import (
    bernstein,
    bernstein_norm_bound,
    halve,
    poly_eval,
    poly_max_unit,
    poly_mul,
    pruned_max_unit,
    taylor_shift,
    to_unit,
)

U = np.linspace(0.0, 1.0, 20001)
coeff_rows = arrays(np.float64, (4, 7), elements=st.floats(-10, 10, allow_nan=False))


def dense(c):
    return poly_eval(c, np.broadcast_to(U, (c.shape[0], U.size)))


@settings(max_examples=60, deadline=None)
@given(coeff_rows)
def test_exact_max_is_at_least_every_sample_and_attained(c):
    vmax, u = poly_max_unit(c)
    d = dense(c)
    assert np.all(vmax >= d.max(axis=1) - 1e-9)
    # attained: the value at the returned point is the returned maximum
    assert np.allclose(poly_eval(c, u[:, None])[:, 0], vmax)


@settings(max_examples=60, deadline=None)
@given(coeff_rows, st.floats(-5, 5))
def test_pruned_max_proves_what_it_skips(c, threshold):
    values, _, exact = pruned_max_unit(c, threshold)
    true = dense(c).max(axis=1)
    assert np.all(values[exact] >= true[exact] - 1e-9)
    # skipped rows are proven below both the threshold and the overall maximum
    assert np.all(true[~exact] <= min(threshold, values.max()) + 1e-9)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, (3, 6, 3), elements=st.floats(-5, 5, allow_nan=False)))
def test_bernstein_norm_bound_is_an_upper_bound(c):
    pts = np.stack([dense(c[:, :, a]) for a in range(3)], axis=-1)
    assert np.all(bernstein_norm_bound(c, 4) >= np.linalg.norm(pts, axis=-1).max(axis=1) - 1e-9)


def test_halves_and_shift_and_product():
    rng = np.random.default_rng(3)
    c = rng.normal(size=(5, 6))
    left, right = halve(bernstein(c))
    assert np.allclose(left, bernstein(to_unit(c, np.full(5, 0.5))))
    shifted = taylor_shift(c[:, :, None], np.full(5, 0.5))[:, :, 0]
    assert np.allclose(right, bernstein(to_unit(shifted, np.full(5, 0.5))))
    # (1 + 2u)(3 − u) = 3 + 5u − 2u²
    p = poly_mul(np.array([[1.0, 2.0]]), np.array([[3.0, -1.0]]))
    assert np.allclose(p, [[3.0, 5.0, -2.0]])
