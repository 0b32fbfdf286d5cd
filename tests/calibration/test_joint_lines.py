"""A quasi-synchronous line in the averages (a speed-fluctuation sinusoid within the record's
resolution of an integer order) must not pull the ring shifts' maximum-likelihood refinement:
:func:`orbitrig.calibration.joint_estimate.line_term` counts it at its measured size."""

from __future__ import annotations

import numpy as np

from orbitrig.calibration.joint_estimate import line_term

N = 704
K = 3
ORDERS = np.array([n for n in range(2, 120) if n % 44])     # ring orders (44 pole pairs)
TRUE_DELTA = np.array([0.0, N / 3.0, 2.0 * N / 3.0])        # sensors at 0/120/240°


def averages(rng: np.random.Generator, line: float) -> tuple[np.ndarray, np.ndarray]:
    """Averages (n, K) of a common ring seen with the true shifts, white noise per sensor
    (variance 1e-10 per order) plus a strong common noise (θ0), and a line of amplitude ``line``
    along the common direction at order 2; the covariance (n, K, K) the bins beside the orders
    would show (the line not in it)."""
    n = ORDERS.size
    G = (rng.normal(size=n) + 1j * rng.normal(size=n)) * 3e-2 / np.sqrt(ORDERS)
    phi = np.exp(2j * np.pi * np.outer(ORDERS, TRUE_DELTA) / N)
    ones = np.ones(K) / np.sqrt(K)
    cov = 1e-10 * np.eye(K)[None] + 1e-3 * np.outer(ones, ones)[None] * np.ones((n, 1, 1))
    noise = (rng.normal(size=(n, K)) + 1j * rng.normal(size=(n, K))) * np.sqrt(0.5e-10)
    common = (rng.normal(size=n) + 1j * rng.normal(size=n)) * np.sqrt(0.5e-3)
    z = phi * G[:, None] + noise + common[:, None] * ones[None, :]
    # the line along the common direction to 1e-3 (each sensor's speed fit follows it a little
    # differently)
    z[0] += line * (ones + np.array([1e-3, -0.5e-3, 0.2e-3]))   # order 2
    return z, cov


def test_a_line_far_above_the_covariance_is_counted_and_noise_is_not() -> None:
    rng = np.random.default_rng(1)
    z, cov = averages(rng, line=1.0)
    phi = np.exp(2j * np.pi * np.outer(ORDERS, TRUE_DELTA) / N)
    term = line_term(cov, z, phi, np.linalg.inv(cov))
    power = np.real(np.einsum("nkk->n", term))
    assert power[0] > 0.5 and np.count_nonzero(power) == 1
    # along the common direction, at the line's measured power
    ones = np.ones(K) / np.sqrt(K)
    assert np.allclose(term[0], power[0] * np.outer(ones, ones), atol=1e-6 * power[0])
    z0, _ = averages(np.random.default_rng(1), line=0.0)
    assert not np.any(line_term(cov, z0, phi, np.linalg.inv(cov)))
