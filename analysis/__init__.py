"""Orbit reconstruction, order-domain processing, bearing-fault indicators and plots (numerics
on arrays).

Modules:

* :mod:`~orbitrig.analysis.orbit` — sensor angles → shaft orbit (θ0, X, Y) on a common time
  base, and the resampling of signals in time;
* :mod:`~orbitrig.analysis.angular_resampling` — the uniform grid of a reference angle and
  signals resampled on it (order-domain signals);
* :mod:`~orbitrig.analysis.synchronous_average` — averages over revolutions and at the cage
  period;
* :mod:`~orbitrig.analysis.order_filters` — zero-phase FFT filters: notch, anti-alias and
  decimation, band limit in orders;
* :mod:`~orbitrig.analysis.fault_order` — the fault-order search and the cage order;
* :mod:`~orbitrig.analysis.order_spectrum` — the Welch PSD against order;
* :mod:`~orbitrig.analysis.indicators` — PCA ellipse and spectral indicator;
* :mod:`~orbitrig.analysis.probes` — the proximity-probe orbit and its resonances;
* :mod:`~orbitrig.analysis.diagnosis` — the diagnosis chain on an orbit;
* :mod:`~orbitrig.analysis.plots` — the matplotlib figures;
* :mod:`~orbitrig.analysis.kernels`, :mod:`~orbitrig.analysis.splines` — compiled kernels (numba);
* :mod:`~orbitrig.analysis.errors` — the analysis errors.
"""

# This folder is the package ``orbitrig.analysis``; imported under its bare folder name (a
# checkout on sys.path) it would be a second copy with its own module state, so that is refused.
if __name__ != "orbitrig.analysis":
    raise ImportError(f"{__name__} is orbitrig.analysis: install orbitrig (pip install -e .) and "
                      "import orbitrig.analysis, not the bare folder name")
