"""The leaderboard publisher: tables, figures, the HTML page and the findings, from the results store.

Generic: what an experiment shows comes from its registered `Presentation` (`shapeuq.experiments`);
the published files go to `leaderboard/` (or `--out`).
"""
