"""Physics of the paper's test rig (Bruand et al. 2020, section 2.5, Fig. 5): a Timoshenko shaft
on rolling bearings with a raceway defect, driven at a set speed; it gives the shaft motion.

Model (details and the reasons for every assumption in ``docs/explanation/physics.md``):

* shaft: :class:`orbitrig.sim.physics.beam.Beam` (10 nodes, 6 dofs per node, paper section 2.1);
* bearings: every ``[[bearing]]`` of the rig at its ``position_m``; the ring that rotates
  (``rotating_ring``) is carried by the shaft, the other one by a housing. Main bearings' housings
  are rigid. The test bearings' fixed rings sit in the loading frame: with ``loading =
  "displacement"`` (default) the frame is rigid and preloaded, its position solved so that at
  static equilibrium each test bearing carries the radial and axial loads, which the shaft passes
  on to the main bearings (the shaft bends, as the paper says); with ``loading = "force"`` (the
  paper's Eq. 1 literally: only the shaft has dofs) the housing is at the nominal centre and the
  opposite load acts on the shaft at the test bearing, which reacts it;
* contact forces: :mod:`orbitrig.sim.physics.bearing` (Eq. 2–9), with the defect on one bearing;
* gravity along ``gravity_deg`` in the sensors' frame; the radial load along ``radial_load_deg``;
* drive: a motor (inertia, PI speed loop) coupled to the shaft by a torsional coupling, or an
  imposed angle Ω t through the coupling, so torque disturbances appear as speed variations;
* damping: modal ratios of the linearised model (or Rayleigh).

Numerics: torsion is written relative to the reference angle Ω t and lateral/axial motion
relative to the static equilibrium u0, so the state stays small; the gyroscopic matrix uses the
set speed. The equations are projected on the modes of the model linearised at u0 (bearings'
tangent stiffness included) up to ``mode_cutoff_hz``; the bearings' nonlinear forces are
evaluated exactly at every stage and the reduced system is integrated in numba, by a fixed-step
ETDRK4 scheme (default) or an adaptive Dormand–Prince 5(4) one. Keeping every mode gives the
full finite-element model, which ``bench/sim.py`` uses as the reference.

Modules, in the order the computation runs:

* :mod:`~orbitrig.sim.physics.params`: the ``[physics]`` and ``[defect]`` keys, defaults and
  validation;
* :mod:`~orbitrig.sim.physics.beam`, :mod:`~orbitrig.sim.physics.bearing`: the shaft's finite
  elements and the rolling-bearing contact model;
* :mod:`~orbitrig.sim.physics.site`, :mod:`~orbitrig.sim.physics.statics`,
  :mod:`~orbitrig.sim.physics.model`: the bearings on the shaft, the static equilibrium and the
  assembled :class:`~orbitrig.sim.physics.model.PhysicsModel` (``build_model``);
* :mod:`~orbitrig.sim.physics.reduction`, :mod:`~orbitrig.sim.physics.integrators`,
  :mod:`~orbitrig.sim.physics.kernels`: the modal reduction, the integrators and their numba
  kernels;
* :mod:`~orbitrig.sim.physics.simulation`: ``simulate`` and the chunked motion source;
* :mod:`~orbitrig.sim.physics.motion_file`: the HDF5 file ``orbitrig simulate`` writes.
"""
