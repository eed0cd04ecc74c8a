"""The protocol's step clock: wall time per step summed over invocations, saved while a step runs."""

import json
import time

import pytest

from skelpipe.bench import clock as clock_module
from skelpipe.bench.clock import StepClock
from skelpipe.errors import BadInput


def test_times_add_up_over_resumed_invocations(tmp_path):
    path = tmp_path / "logs" / "timings.json"
    first = StepClock(path)
    with first.step("train"):
        time.sleep(0.05)
    second = StepClock(path)                     # a resumed protocol on the same folder
    with second.step("train"):
        time.sleep(0.05)
    with second.step("rollouts"):
        pass
    saved = json.loads(path.read_text())
    assert saved["invocations"] == 2
    assert 0.1 <= saved["steps_s"]["train"] < 5.0
    report = second.report()
    assert abs(report["total"] - report["train"] - report["rollouts"]) < 1e-9


def test_a_killed_step_keeps_the_time_it_ran(tmp_path, monkeypatch):
    monkeypatch.setattr(clock_module, "HEARTBEAT_S", 0.02)
    path = tmp_path / "timings.json"
    c = StepClock(path)
    with c.step("train"):
        time.sleep(0.2)
        mid_step = json.loads(path.read_text())["steps_s"]["train"]   # what a kill here would leave
    assert mid_step >= 0.1


def test_a_damaged_timings_file_is_one_line_error_and_stays(tmp_path):
    path = tmp_path / "timings.json"
    path.write_text("{not json")
    with pytest.raises(BadInput, match="unreadable step timings"):
        StepClock(path)
    assert path.read_text() == "{not json"                 # nothing overwritten
