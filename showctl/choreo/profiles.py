"""Scalar time profiles shared by all drones of a move, with exact derivatives.

Every profile returns (value, first derivative, second derivative) at times ``t_s`` (any shape)
and is at rest at both ends (first and second derivatives 0), so moves join C2.

* :func:`min_jerk`: s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = t/T (rest to rest). Peaks: s' = 1.875/T at
  τ = ½, |s''| = 5.7735/T² (10/√3) at τ = ½ ∓ √3/6.
* :func:`ramp_profile`: rate ramps 0 → r by the cubic smoothstep g(u) = 3u² − 2u³ over T_r
  (g'(0) = g'(1) = 0, so φ̈ is continuous and 0 at the ends), stays r, ramps back;
  φ(T) = 1 needs r = 1/(T − T_r). Peak |φ̈| = 1.5·r/T_r. φ is of degree 4 on the ramps.
* :func:`envelope`: 0 → 1 by the quintic smoothstep over T_r, 1, back to 0 over the last T_r
  (ë(0) = 0 too, which a wave needs because its acceleration contains ë·sin).
"""

from __future__ import annotations

import numpy as np

MIN_JERK_PEAK_SPEED = 1.875
"""max s'(τ) of the minimum-jerk profile (at τ = 1/2): peak speed = 1.875·D/T."""
MIN_JERK_PEAK_ACCEL = 10.0 / np.sqrt(3.0)
"""max |s''(τ)| = 10/√3 ≈ 5.7735 (at τ = 1/2 ∓ √3/6): peak acceleration = 5.7735·D/T²."""
RAMP_PEAK_ACCEL = 1.5
"""max g'(u) of the cubic smoothstep rate ramp: peak φ̈ = 1.5·r/T_r."""

Triple = tuple[np.ndarray, np.ndarray, np.ndarray]


def smoothstep5(u: np.ndarray) -> Triple:
    """g(u) = 10u³ − 15u⁴ + 6u⁵ and its first two derivatives, u clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    g = u**3 * (10.0 + u * (-15.0 + 6.0 * u))
    g1 = 30.0 * u**2 * (1.0 - u) ** 2
    g2 = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return g, g1, g2


def min_jerk(t_s: np.ndarray, duration_s: float) -> Triple:
    """s(t), ṡ(t) (1/s), s̈(t) (1/s²) of the minimum-jerk profile from 0 to 1 over T."""
    g, g1, g2 = smoothstep5(np.asarray(t_s, dtype=float) / duration_s)
    return g, g1 / duration_s, g2 / duration_s**2


def smoothstep3(u: np.ndarray) -> Triple:
    """g(u) = 3u² − 2u³, g', and G(u) = ∫₀ᵘ g = u³ − u⁴/2 (so G(1) = ½), u clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u**2 * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u), u**3 * (1.0 - 0.5 * u)


def ramp_profile(t_s: np.ndarray, duration_s: float, ramp_s: float) -> Triple:
    """φ(t), φ̇, φ̈: progress 0 → 1 over T with smooth rate ramps of length T_r ≤ T/2.

    φ̇ = r·g(t/T_r) on the first ramp, r in the middle, r·g((T − t)/T_r) on the last ramp,
    r = 1/(T − T_r); φ = r·T_r·G(t/T_r) on the first ramp.
    """
    t = np.clip(np.asarray(t_s, dtype=float), 0.0, duration_s)
    T, Tr = duration_s, min(ramp_s, duration_s / 2)
    r = 1.0 / (T - Tr)
    g_in, g1_in, G_in = smoothstep3(t / Tr)
    g_out, g1_out, G_out = smoothstep3((T - t) / Tr)
    first = t < Tr
    last = t > T - Tr
    phi = np.where(first, r * Tr * G_in, np.where(last, 1.0 - r * Tr * G_out, r * (Tr / 2 + (t - Tr))))
    dphi = np.where(first, r * g_in, np.where(last, r * g_out, r))
    ddphi = np.where(first, r * g1_in / Tr, np.where(last, -r * g1_out / Tr, 0.0))
    return phi, dphi, ddphi


def envelope(t_s: np.ndarray, duration_s: float, ramp_s: float) -> Triple:
    """e(t), ė, ë: rises 0 → 1 over T_r, holds 1, falls to 0 over the last T_r (T_r ≤ T/2)."""
    t = np.clip(np.asarray(t_s, dtype=float), 0.0, duration_s)
    T, Tr = duration_s, min(ramp_s, duration_s / 2)
    g_in, g1_in, g2_in = smoothstep5(t / Tr)
    g_out, g1_out, g2_out = smoothstep5((T - t) / Tr)
    first = t < Tr
    last = t > T - Tr
    e = np.where(first, g_in, np.where(last, g_out, 1.0))
    de = np.where(first, g1_in / Tr, np.where(last, -g1_out / Tr, 0.0))
    dde = np.where(first, g2_in / Tr**2, np.where(last, g2_out / Tr**2, 0.0))
    return e, de, dde
