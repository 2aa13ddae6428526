"""Named salts of the random streams derived from a seed, in one place so that no two collide.

A salt is a word appended to a seed in a `numpy.random.SeedSequence` (`Context.rng(*salt)` or
`SeedSequence([seed, salt, ...])`): streams with different salts are independent, and changing a
salt changes every number drawn from its stream (and so the results that use it).
"""

from __future__ import annotations

LAPLACE_DRAWS = 0x1A9  # Laplace: MAP starts and mixture draws
MCMC_INIT = 0x5A4D  # HMC/NUTS: chain starting points
ATLAS_DRAW = 0xA71A5  # the atlas-* datasets: z* of each draw (and its redraws)
SURFACE_SAMPLES = 0x6E0  # geometry metrics: area-uniform samples on the two meshes compared
COHORT_SIZE_STRATA = 999  # the cohort: permutation of size strata within a split and sex
TRAIN_INIT = 1  # atlas training: normalisation and initial latents
TRAIN_EPOCH = 2  # atlas training: each epoch's permutation of the sample pools

SALTS = {name: value for name, value in dict(globals()).items() if name.isupper()}
