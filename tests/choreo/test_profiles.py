"""Time profiles and Hermite pieces against hand-computed numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from showctl.choreo.hermite import quintic_hermite
from showctl.choreo.profiles import (
    MIN_JERK_PEAK_ACCEL,
    MIN_JERK_PEAK_SPEED,
    envelope,
    min_jerk,
    ramp_profile,
)


def test_min_jerk_values_and_peaks() -> None:
    T = 4.0
    s, ds, dds = min_jerk(np.array([0.0, 2.0, 4.0]), T)
    np.testing.assert_allclose(s, [0, 0.5, 1])
    # ṡ(T/2) = 30·(1/2)²·(1/2)²/T = 1.875/T
    assert ds[1] == pytest.approx(1.875 / T)
    np.testing.assert_allclose([ds[0], ds[2], dds[0], dds[1], dds[2]], 0, atol=1e-15)
    u = 0.5 - math.sqrt(3) / 6
    _, _, a = min_jerk(np.array([u * T]), T)
    assert a[0] == pytest.approx(MIN_JERK_PEAK_ACCEL / T**2)
    assert MIN_JERK_PEAK_ACCEL == pytest.approx(5.7735, abs=1e-4)
    assert MIN_JERK_PEAK_SPEED == 1.875


def test_ramp_profile_hand_values() -> None:
    # T = 10, T_r = 2: cruise rate r = 1/8; φ(T_r) = r·T_r·G(1) = 1/8; φ(5) = 1/8·(1 + 3) = 0.5.
    t = np.array([0.0, 1.0, 2.0, 5.0, 10.0])
    phi, dphi, ddphi = ramp_profile(t, 10.0, 2.0)
    # φ(1) = r·T_r·G(1/2) = (1/8)·2·(1/8 − 1/32) = 0.0234375.
    np.testing.assert_allclose(phi, [0, 0.0234375, 1 / 8, 0.5, 1])
    np.testing.assert_allclose(dphi, [0, 1 / 16, 1 / 8, 1 / 8, 0])
    # φ̈ peak = r·g'(1/2)/T_r = (1/8)·1.5/2 at t = 1.
    assert ddphi[1] == pytest.approx(1.5 / 16)
    assert ddphi[0] == 0 and ddphi[-1] == 0


def test_profiles_derivatives_match_finite_differences() -> None:
    t = np.linspace(0.01, 9.99, 997)
    h = 1e-6
    for f in (lambda x: ramp_profile(x, 10.0, 3.0), lambda x: envelope(x, 10.0, 3.0), lambda x: min_jerk(x, 10.0)):
        p, d, dd = f(t)
        np.testing.assert_allclose((f(t + h)[0] - f(t - h)[0]) / (2 * h), d, atol=1e-7)
        np.testing.assert_allclose((f(t + h)[1] - f(t - h)[1]) / (2 * h), dd, atol=1e-6)


def test_envelope_rest_at_ends() -> None:
    e, de, dde = envelope(np.array([0.0, 5.0, 10.0]), 10.0, 2.0)
    np.testing.assert_allclose(e, [0, 1, 0])
    np.testing.assert_allclose(de, 0, atol=1e-15)
    np.testing.assert_allclose(dde, 0, atol=1e-15)


def test_hermite_reproduces_a_quintic() -> None:
    rng = np.random.default_rng(3)
    c = rng.normal(size=(6, 2))
    h = 0.8
    t = np.array([0.0, h])
    P = np.stack([np.polynomial.polynomial.polyval(t, c[:, k]) for k in range(2)], axis=-1)
    dc = np.polynomial.polynomial.polyder(c, 1, axis=0)
    ddc = np.polynomial.polynomial.polyder(c, 2, axis=0)
    V = np.stack([np.polynomial.polynomial.polyval(t, dc[:, k]) for k in range(2)], axis=-1)
    A = np.stack([np.polynomial.polynomial.polyval(t, ddc[:, k]) for k in range(2)], axis=-1)
    out = quintic_hermite(np.array([h]), P, V, A)
    np.testing.assert_allclose(out[0], c, atol=1e-12)


def test_hermite_hand_case() -> None:
    # From rest at 0 to rest at 1 over h = 1: the minimum-jerk quintic 10τ³ − 15τ⁴ + 6τ⁵.
    z = np.zeros((2, 1))
    out = quintic_hermite(np.array([1.0]), np.array([[0.0], [1.0]]), z, z)
    np.testing.assert_allclose(out[0, :, 0], [0, 0, 0, 10, -15, 6], atol=1e-12)
