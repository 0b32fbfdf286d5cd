"""Encoder pole-signature estimation, calibration tables and edge-to-angle mapping (numerics on
arrays, plus the calibration-table file format). docs/how-to/calibrate.md is the engineer's guide.

Modules:

* :mod:`~orbitrig.calibration.sequence` — edge numbering with missing edges (sequence numbers,
  timing, level parity);
* :mod:`~orbitrig.calibration.speed` — the smooth angle–time fit (P-spline);
* :mod:`~orbitrig.calibration.signature` — the estimator (backfitting of the speed fit and the
  signature, table order and revolution origin), built from
  :mod:`~orbitrig.calibration.sensor_track` (one sensor's edges, speed fit and residual),
  :mod:`~orbitrig.calibration.revolution_average` (the synchronous average over complete
  revolutions), :mod:`~orbitrig.calibration.single_estimate` and
  :mod:`~orbitrig.calibration.joint_estimate` (the two combination steps; the latter's per-order
  algebra compiled in :mod:`~orbitrig.calibration.joint_kernels`),
  :mod:`~orbitrig.calibration.uniform_angle` (edges ↔ uniform true-angle grid) and
  :mod:`~orbitrig.calibration.spectral` (FFTs along the revolution, pole-pair orders);
* :mod:`~orbitrig.calibration.period_check` — the revolution period of the edge pattern against
  the rig's edge count;
* :mod:`~orbitrig.calibration.angle` — edges → angle samples, nominal or with a table (origin,
  direction, re-synchronisation after gaps, wrong-encoder refusal);
* :mod:`~orbitrig.calibration.table` — the JSON calibration file (write, load, validate, check a
  rig);
* :mod:`~orbitrig.calibration.procedure` — the procedure on a recording's arrays
  (:func:`~orbitrig.calibration.procedure.estimate_from_edges`,
  :func:`~orbitrig.calibration.procedure.make_table`,
  :func:`~orbitrig.calibration.procedure.angles_from_edges`, truth comparison);
* :mod:`~orbitrig.calibration.defaults` — defaults shared by the procedure and the CLI;
* :mod:`~orbitrig.calibration.errors` — ``CalibrationError`` and its subclasses.
"""

# This folder is the package ``orbitrig.calibration``; imported under its bare folder name (a
# checkout on sys.path) it would be a second copy with its own module state, so that is refused.
if __name__ != "orbitrig.calibration":
    raise ImportError(f"{__name__} is orbitrig.calibration: install orbitrig (pip install -e .) "
                      "and import orbitrig.calibration, not the bare folder name")
