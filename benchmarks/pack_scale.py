"""Pack at scale: pack time and peak memory for 1,250 .. 10,000 tiny episodes (docs/benchmarks.md).

One real 1-frame synthetic episode (64x48 H.264, the synthetic state and keypoints) is written
through the library, then copied under N keys; each pack runs in a fresh process so its peak
RSS is its own. Linear growth shows as a constant time and memory per episode.

    .venv/bin/python benchmarks/pack_scale.py [--sizes 1250,2500,5000,10000] [--no-write]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from common import machine, table, write_section

PACK = """
import json, resource, sys, time
from skelpipe.dataset import Dataset
ds = Dataset.open(sys.argv[1])
t = time.perf_counter()
ds.pack()
print(json.dumps({"pack_s": time.perf_counter() - t,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def make_dataset(root: Path, count: int) -> None:
    """A dataset of ``count`` copies of one real 1-frame episode (keys ep-000000 ..)."""
    from skelpipe.dataset import Dataset
    from skelpipe.dataset.files import write_json
    from skelpipe.synthetic import SyntheticEpisode, synthetic_spec, write_synthetic_episode

    ds = Dataset.create_or_open(root, synthetic_spec())
    with ds.writer("template", "identity-template") as w:
        write_synthetic_episode(w, SyntheticEpisode(1, 0))
    template = ds.episode_dir("template")
    record = json.loads((template / "episode.json").read_text())
    keys = [f"ep-{i:06d}" for i in range(count)]
    for key in keys:
        dst = ds.episode_dir(key)
        shutil.copytree(template, dst)
        (dst / "episode.json").write_text(json.dumps(record | {"key": key, "identity": f"identity-{key}"}))
    shutil.rmtree(template)
    write_json(ds.work / "order.json", keys)


def slope(rows: list[list], column: int) -> float:
    """Least-squares growth of ``column`` per episode (column 0)."""
    import numpy as np

    x = np.array([r[0] for r in rows], float)
    y = np.array([r[column] for r in rows], float)
    return float(np.polyfit(x, y, 1)[0]) if len(rows) > 1 else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1250,2500,5000,10000", help="episode counts, comma-separated")
    ap.add_argument("--no-write", action="store_true", help="do not update docs/benchmarks.md")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in args.sizes.split(",")):
            root = Path(tmp) / f"d{n}"
            make_dataset(root, n)
            out = subprocess.run([sys.executable, "-c", PACK, str(root)], check=True, capture_output=True, text=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            size_mb = sum(p.stat().st_size for p in (root / ".skelpipe" / "current").resolve().rglob("*")
                          if p.is_file()) / 2**20
            rows.append([n, round(r["pack_s"], 1), round(1000 * r["pack_s"] / n, 2), round(r["peak_rss_mb"]),
                         round(size_mb, 1)])
            print(rows[-1], flush=True)
            shutil.rmtree(root)
    md = "\n".join([
        "## pack at scale",
        "",
        "`skelpipe pack` of N tiny episodes (each one 64x48 H.264 frame plus its state and keypoints; "
        "a real episode written through the library, copied under N keys), one fresh process per N.",
        "",
        table(["episodes", "pack s", "ms / episode", "peak RSS MiB", "packed MiB"], rows),
        "",
        f"Growth from {rows[0][0]} to {rows[-1][0]} episodes: {slope(rows, 1) * 1000:.2f} ms and "
        f"{slope(rows, 3) * 1024:.0f} KiB of peak RSS per added episode (the rest of the RSS is the "
        "interpreter and its libraries).",
        "",
        f"Machine: {machine()} (shared). Run: `.venv/bin/python benchmarks/pack_scale.py`.",
    ])
    print(md)
    if not args.no_write:
        write_section("pack_scale", md)


if __name__ == "__main__":
    main()
