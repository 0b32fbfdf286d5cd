"""Reading noise that is the same whatever the chunking: a fixed table of standard normal
values indexed by a hash (splitmix64) of (stream seed, sample index), one lookup per value."""

from __future__ import annotations

import numba
import numpy as np

NOISE_TABLE_BITS = 16

# The table is drawn once from a fixed seed and normalised to mean 0, standard deviation 1.
_NORMALS = np.random.default_rng(0x6F726269).standard_normal(1 << NOISE_TABLE_BITS)
_NORMALS = (_NORMALS - _NORMALS.mean()) / _NORMALS.std()


def normal_table() -> np.ndarray:
    """The shared table of standard normal values used by every hashed noise stream."""
    return _NORMALS


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def mix64(z):
    """splitmix64 finaliser (uint64 → uint64)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def hashed_normal(seed, index, normals):
    """A standard normal value for (seed, index): the same whatever the chunking."""
    z = mix64(np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(index))
    return normals[z & np.uint64(normals.size - 1)]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def hashed_normals(seed, first, count, normals):
    """``count`` hashed normals for indices first, first+1, … (float64 array)."""
    out = np.empty(count, np.float64)
    for k in range(count):
        out[k] = hashed_normal(seed, first + k, normals)
    return out
