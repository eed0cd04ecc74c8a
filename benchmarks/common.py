"""Shared helpers of the benchmark scripts: tables, peak memory, and docs/benchmarks.md sections."""

from __future__ import annotations

import platform
import re
import resource
from collections.abc import Sequence
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
HEADER = """# Benchmarks

Each section is written by one script under `benchmarks/` (`make bench` runs them all). Speeds
are frames (or clips, or steps) per second on the machine named in the section; the *floor* is
the bare decode/encode cost of the same frames measured in the same run, and the ratio says how
close a stage comes to it (1.0 = as fast as bare video I/O).
"""


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def cpu_steal_s() -> float:
    """CPU seconds the hypervisor has taken from this machine's vCPUs since boot, all CPUs together
    (``steal`` in /proc/stat; 0 where it is unreadable). Differences around a run show how much of
    the machine the host gave to others meanwhile."""
    import os

    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def warm_imports() -> None:
    """Import what the stages import on first use (scipy for the lift and TF interpolation; pandas,
    which pyarrow imports at its first ``pa.array`` where pandas is installed, ~0.35 s), so a timed
    run excludes one-off library imports, as the floors do. Start-up, imports included, is measured
    from process start in the stage_memory section."""
    import pyarrow as pa
    import scipy.linalg  # noqa: F401 - imported to be loaded, not used
    import scipy.optimize  # noqa: F401 - imported to be loaded, not used
    import scipy.spatial.transform  # noqa: F401 - imported to be loaded, not used

    pa.array([0])


def machine() -> str:
    import os

    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A Markdown table (also printed as-is to the terminal)."""
    def fmt(x: object) -> str:
        return f"{x:.3g}" if isinstance(x, float) else str(x)

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(fmt(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


def write_section(name: str, markdown: str) -> None:
    """Replace (or append) the section between ``<!-- name:start -->`` and ``<!-- name:end -->``."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = DOC.read_text() if DOC.is_file() else HEADER
    block = f"{start}\n{markdown.rstrip()}\n{end}"
    pattern = re.compile(re.escape(start) + ".*?" + re.escape(end), re.S)
    text = pattern.sub(lambda _: block, text) if pattern.search(text) else text.rstrip() + "\n\n" + block + "\n"
    DOC.parent.mkdir(parents=True, exist_ok=True)
    DOC.write_text(text)
