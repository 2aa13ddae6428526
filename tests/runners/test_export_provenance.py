"""The export says where each row comes from: suite, registered names, times, host and versions."""

import datetime as dt
import socket

import pandas as pd
from harness_helpers import toy_suite

from shapeuq.cli import main
from shapeuq.core.registry import METHODS


def test_export_has_suite_names_times_host_and_versions(discovered, tmp_path):
    results = tmp_path / "results"
    suite = toy_suite(tmp_path, ['method = "toy-mean"\nlabel = "toy-mean (a label)"'])
    args = ["--plugin", "shapeuq_testplugin", "--results", str(results)]
    assert main(["run", str(suite), "--quiet", "--jobs", "1", *args]) == 0
    out = tmp_path / "cells.csv"
    assert main(["export", "--format", "csv", "--out", str(out), *args]) == 0
    frame = pd.read_csv(out)
    assert list(frame.columns[:16]) == ["key", "experiment", "method", "shape", "scenario", "repetition", "status",
                                        "runtime_s", "suite", "method_name", "scenario_name", "started_at",
                                        "finished_at", "host", "method_version", "shapeuq_version"]
    row = frame.iloc[0]
    assert (row["suite"], row["method"], row["method_name"], row["scenario_name"]) == (
        "toyrun", "toy-mean (a label)", "toy-mean", "toy-points")
    assert row["host"] == socket.gethostname() and str(row["method_version"]) == str(METHODS.get("toy-mean").version)
    start, end = dt.datetime.fromisoformat(row["started_at"]), dt.datetime.fromisoformat(row["finished_at"])
    assert start <= end
