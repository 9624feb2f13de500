"""Quantities of interest of a field: the precession, erf bands and band contours, the one record of
results, and the rate-independent Coulomb companion."""
