"""Orbit reconstruction, order-domain processing, bearing-fault indicators and plots (numerics
on arrays)."""

# This folder is the package ``orbitrig.analysis``; imported under its bare folder name (a checkout on
# sys.path) it would be a second copy with its own module state, so that is refused.
if __name__ != "orbitrig.analysis":
    raise ImportError(f"{__name__} is orbitrig.analysis: install orbitrig (pip install -e .) and import "
                      "orbitrig.analysis, not the bare folder name")
