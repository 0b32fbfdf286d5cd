"""The calibration's default settings, in a module without numerical imports (the command line
shows them in its help without loading the estimator)."""

#: spline knots per revolution of the smooth angle–time fit (1.5 to 4.5 are sensible: more
#: follow faster speed fluctuation, fewer leave less of the signature to the fit)
KNOTS_PER_REV = 3.3
