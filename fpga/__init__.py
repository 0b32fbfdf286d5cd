"""Capture core: the HDL-independent spec (SPEC.md), the bit-exact reference model, the one
word codec, the register map and the rig-file schema. Imports nothing else of orbitrig."""

# This folder is the package ``orbitrig.fpga``; imported under its bare folder name (a checkout on
# sys.path) it would be a second copy with its own module state, so that is refused.
if __name__ != "orbitrig.fpga":
    raise ImportError(f"{__name__} is orbitrig.fpga: install orbitrig (pip install -e .) and "
                      "import orbitrig.fpga, not the bare folder name")
