"""Video priors of the fit: attention-guided track seeding, the built-in OpenCV tracker and
CoTracker-style track files, depth maps (reading, validation, corruption) and the PnP
substitute for a depth prior.

Every sub-module is imported lazily by its user (``from rigpapr_fit.priors.tracking import ...``);
importing this package has no side effects.
"""
