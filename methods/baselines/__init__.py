"""Normal-based UQ baselines without a shape prior, reimplemented on a regular grid.

`spsr` (stochastic Poisson surface reconstruction) and `bssd` (Bayesian smooth signed distance),
plus their distance-unit variants `spsr-dist` and `bssd-dist`; `grid` holds the shared grid
machinery and `GridReconstruction`.
"""
