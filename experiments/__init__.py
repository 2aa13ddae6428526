"""The experiments: one module per experiment (or family of experiments).

Each module registers its `Experiment` (the metric functions its cells run, with their options)
and says how the leaderboard shows it (`Presentation`: table, figures, findings checks), with
any metric or figure only it uses. `runners.discovery` imports every module of this package, so
a new experiment is one module here plus one table in a suite file (`suites/*.toml`).
"""
