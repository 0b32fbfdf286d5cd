"""Physics and emulation: shaft/bearing dynamics, encoder, angle-sensor and probe models, and the
emulated sbRIO that serves words through the nifpga Session interface."""

# This folder is the package ``orbitrig.sim``; imported under its bare folder name (a checkout on
# sys.path) it would be a second copy with its own module state, so that is refused.
if __name__ != "orbitrig.sim":
    raise ImportError(f"{__name__} is orbitrig.sim: install orbitrig (pip install -e .) and import "
                      "orbitrig.sim, not the bare folder name")
