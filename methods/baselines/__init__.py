"""Normal-based UQ baselines without a shape prior, reimplemented in numpy/scipy.

`spsr` (stochastic Poisson surface reconstruction) and `bssd` (Bayesian smooth signed distance)
on a regular grid, plus their distance-unit variants `spsr-dist` and `bssd-dist`; `geospsr`
(GeoSPSR, the same Poisson model as a Gaussian process on the torus, no grid); `grid` holds the
shared grid machinery, `GridReconstruction` and the meshing rule; `reference` the deterministic
screened-Poisson reconstruction the baselines' mean geometry is compared with.
"""
