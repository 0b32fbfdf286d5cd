"""Adapters: device sessions (nifpga or emulator by entry point), acquisition, HDF5 recordings,
iC-MQ configuration, rig drive, campaigns, and the ``orbitrig`` command line."""

# This folder is the package ``orbitrig.host``; imported under its bare folder name (a checkout on
# sys.path) it would be a second copy with its own module state, so that is refused.
if __name__ != "orbitrig.host":
    raise ImportError(f"{__name__} is orbitrig.host: install orbitrig (pip install -e .) and "
                      "import orbitrig.host, not the bare folder name")
