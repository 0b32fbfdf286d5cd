"""orbitrig: acquisition, calibration and orbit analysis for angle-sensor bearing rigs."""
