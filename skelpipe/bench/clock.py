"""Wall time per protocol step, summed over every invocation on one output folder.

A protocol that is interrupted and resumed reports the time each step really took: the clock
keeps ``OUT/logs/timings.json`` (seconds per step, the number of invocations) and rewrites it
every ``HEARTBEAT_S`` while a step runs, so a killed invocation loses at most that much time.
"""

from __future__ import annotations

import json
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from ..dataset.files import atomic_write_text
from ..errors import BadInput

#: seconds between rewrites of the timings file while a step runs
HEARTBEAT_S = 30.0


class StepClock:
    """``with clock.step("train"): ...`` adds the block's wall time (s) to the step's total."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        try:
            saved = json.loads(self.path.read_text()) if self.path.is_file() else {}
            self.totals: dict[str, float] = {k: float(v) for k, v in saved.get("steps_s", {}).items()}
            self.invocations = int(saved.get("invocations", 0)) + 1
        except (ValueError, TypeError, AttributeError):
            raise BadInput(self.path, "unreadable step timings; delete the file to start the clock afresh") from None
        self._lock = threading.Lock()
        self._save()

    def _save(self) -> None:
        with self._lock:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.path, json.dumps({"invocations": self.invocations, "steps_s": self.totals},
                                                    indent=1) + "\n")

    @contextmanager
    def step(self, name: str):
        before, t0, done = self.totals.get(name, 0.0), time.perf_counter(), threading.Event()

        def beat() -> None:
            while not done.wait(HEARTBEAT_S):
                self.totals[name] = before + time.perf_counter() - t0
                self._save()

        beater = threading.Thread(target=beat, daemon=True)
        beater.start()
        try:
            yield
        finally:
            done.set()
            beater.join()
            self.totals[name] = before + time.perf_counter() - t0
            self._save()

    def report(self) -> dict[str, float]:
        """Seconds per step summed over the invocations, and their ``total``."""
        return {**self.totals, "total": sum(self.totals.values())}


__all__ = ["StepClock", "HEARTBEAT_S"]
