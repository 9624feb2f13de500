"""Published experimental laws of split-bottom flows, used as guesses (where to refine a mesh) and as
references (the demos, the report): never fitted to or tuned from our own results."""

from __future__ import annotations


def fenistein_centre(height_ratio):
    """Surface band centre of Fenistein & van Hecke, Nature 425, 256 (2003) and Fenistein, van de Meent &
    van Hecke, PRL 92, 094301 (2004): (R_s - R_c) / R_s = (H / R_s)^(5/2), i.e. R_c / R_s = 1 - (H/R_s)^(5/2).
    Takes floats and NumPy arrays."""
    return 1.0 - height_ratio**2.5
