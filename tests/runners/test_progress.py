"""The progress line moves without cell events (a timer redraws elapsed time and the running cells),
keeps its bar at 80-120 columns, and on Dask names the running cells and the dashboard."""

import io
import threading

from shapeuq.runners.execute import dashboard_line, dask_running
from shapeuq.runners.progress import BAR_MIN, Progress, clock_text


class Terminal(io.StringIO):
    def isatty(self):
        return True


class FakeClock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


class Cell:
    experiment, scenario_label, repetition = "samplers", "surface_points[n=100]", 0

    def __init__(self, i, method="nuts-numpyro (noise model)"):
        self.key, self.shape, self.method_label = f"k{i}", f"test-{i}", method


def last_line(stream):
    return stream.getvalue().split("\r\x1b[K")[-1]


def bar_width(line):
    return len(line[line.index("[") + 1:line.index("]")])


def test_the_line_redraws_on_a_tick_with_elapsed_time_and_running_cells():
    clock, term = FakeClock(), Terminal()
    prog = Progress(33, False, already=0, jobs=2, stream=term, clock=clock, timer=False, width=100)
    assert "0/33 0s | waiting for the first cell" in last_line(term)
    prog.start(Cell(0))
    prog.start(Cell(1))
    clock.now += 78
    prog.tick()  # no cell event: the tick alone moves the clock on the line
    line = last_line(term)
    assert "0/33 1m18s" in line and "running 2: samplers/nuts-numpyro (noise model)/test-0" in line
    prog.update("ok", Cell(0))
    clock.now += 12
    prog.tick()
    line = last_line(term)
    assert "1/33 1m30s ~" in line and "| ok 1 |" in line and "running 1: " in line and "test-0" not in line
    prog.close()


def test_the_bar_keeps_its_share_at_80_to_120_columns():
    for width in (80, 100, 120):
        term = Terminal()
        prog = Progress(33, False, already=0, stream=term, clock=FakeClock(), timer=False, width=width)
        for i in range(6):
            prog.start(Cell(i, method="a-long-method-label (with its own long variant name)"))
        prog.update("failed", Cell(5), "RuntimeError: boom")
        line = last_line(term)
        assert len(line) < width and bar_width(line) >= max(BAR_MIN, width // 5)
        assert "failed 1" in line and line.endswith("…")  # the running cells are cut, not the bar
        prog.close()


def test_the_timer_thread_redraws_and_stops():
    term, drawn = Terminal(), threading.Event()
    prog = Progress(3, False, already=0, stream=term, interval=0.01)
    prog.poll = lambda: drawn.set() or {}
    assert drawn.wait(10)  # the thread ticked without any cell event
    prog.close()
    assert not prog._thread.is_alive() and term.getvalue().endswith("\n")


def test_a_log_gets_a_heartbeat_line_when_no_cell_ends():
    clock, log = FakeClock(), io.StringIO()
    prog = Progress(33, False, already=0, stream=log, clock=clock, heartbeat_s=60)
    prog.start(Cell(0))
    clock.now += 59
    prog.tick()
    assert len(log.getvalue().splitlines()) == 1  # the head line only
    clock.now += 1
    prog.tick()
    assert log.getvalue().splitlines()[-1].startswith("cells 0/33 (0%)")
    assert "60 s; running: samplers/" in log.getvalue() and "\r" not in log.getvalue()


def test_dask_running_cells_and_dashboard_are_asked_of_the_client():
    class TaskState:
        def __init__(self, key):
            self.key = key

    class WorkerState:
        def __init__(self, *keys):
            self.executing = {TaskState(k): 1.0 for k in keys}

    class Scheduler:
        workers = {"a": WorkerState("cell-k0"), "b": WorkerState(), "c": WorkerState("cell-k2")}

    class Client:
        dashboard_link = "http://127.0.0.1:8787/status"
        services = {"dashboard": 8787}

        def run_on_scheduler(self, fn):
            return fn(dask_scheduler=Scheduler())

        def scheduler_info(self):
            return {"services": self.services}

    assert dask_running(Client()) == ["cell-k0", "cell-k2"]
    assert dashboard_line(Client()).startswith("Dask dashboard: http://127.0.0.1:8787/status")
    Client.services = {}  # distributed still gives a link then: it must not be shown
    assert "none" in dashboard_line(Client()) and "8787" not in dashboard_line(Client())


def test_clock_text():
    assert [clock_text(s) for s in (0, 45.9, 78, 3599, 7500)] == ["0s", "45s", "1m18s", "59m59s", "2h05m"]
