"""Spectra of per-edge signatures along the revolution: one-thread FFTs along the last axis
(one dispatch for many rows), the mask of the pole-pair orders and the removal of the
unobservable low orders (the mean and order 1)."""

from __future__ import annotations

import numpy as np
import scipy.fft


def pole_orders(n_orders: int, pole_pairs: int) -> np.ndarray:
    """Mask of the orders 0..n_orders-1 that are multiples of the pole-pair count."""
    n = np.arange(n_orders)
    mask: np.ndarray = (n % max(pole_pairs, 1)) == 0
    return mask


def remove_low_orders(c: np.ndarray) -> np.ndarray:
    """``c`` without its mean and its once-per-revolution component (the unobservable part);
    along the last axis (one signature per row)."""
    c = np.asarray(c, dtype=np.float64)
    f = rfft_rows(c)
    f[..., :2] = 0.0
    return irfft_rows(f, c.shape[-1])


def rfft_rows(x: np.ndarray) -> np.ndarray:
    """rfft along the last axis, one thread (many rows per call: one dispatch for all)."""
    f: np.ndarray = scipy.fft.rfft(x, axis=-1, workers=1)
    return f


def irfft_rows(f: np.ndarray, n: int) -> np.ndarray:
    """irfft of length n along the last axis, one thread."""
    x: np.ndarray = scipy.fft.irfft(f, n, axis=-1, workers=1)
    return x
