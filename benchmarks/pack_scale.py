"""Pack at scale: ``skelpipe pack`` of 1,000 .. 100,000 tiny episodes, its time and peak memory (docs/benchmarks.md).

One real 1-frame synthetic episode (64x48 H.264, the synthetic state and keypoints) is written
through the library and copied under N keys (``skelpipe.synthetic.write_copies``: its parquet and
mp4 hard-linked, an ``episode.json`` of its own per key). Then ``skelpipe pack DATASET --quiet``
runs as a child process; its peak RSS, user + system CPU time (``os.wait4``) and wall time are
its own. A pack of the empty dataset gives the start-up (interpreter, imports) that the
per-episode figures leave out. Writes the whole "pack at scale" section, reading included.

    .venv/bin/python benchmarks/pack_scale.py [--sizes 1000,10000,100000] [--tmp DIR] [--results F.jsonl] [--no-write]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import machine, table, write_section

#: disk per episode: its episode.json (~23 KB) and folder, plus its share of the pack (~3 KB)
BYTES_PER_EPISODE = 40_000


def pack_command(root: Path) -> list[str]:
    """``skelpipe pack ROOT --quiet``: the console script beside this interpreter, else ``-m``."""
    script = Path(sys.executable).with_name("skelpipe")
    head = [str(script)] if script.is_file() else [sys.executable, "-m", "skelpipe.cli"]
    return head + ["pack", str(root), "--quiet"]


def run_pack(root: Path) -> dict[str, float]:
    """Run ``skelpipe pack`` on ``root`` as a child: wall s, CPU s (user + system), peak RSS MiB."""
    t = time.perf_counter()
    proc = subprocess.Popen(pack_command(root), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode()
    proc.stderr.close()
    if proc.returncode:
        raise SystemExit(f"skelpipe pack {root} failed ({proc.returncode}): {err.strip()[-2000:]}")
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "rss_mib": usage.ru_maxrss / 1024}


def packed_facts(root: Path) -> dict[str, float]:
    """Size of the pack (MiB), its file counts and the Arrow size of a meta/episodes row (KiB)."""
    import pyarrow.parquet as pq

    live = (root / ".skelpipe" / "current").resolve()
    files = [p for p in live.rglob("*") if p.is_file()]
    episodes = sorted(live.glob("meta/episodes/*/*.parquet"))
    first = pq.read_table(episodes[0])
    return {"mib": sum(p.stat().st_size for p in files) / 2**20, "episodes_files": len(episodes),
            "data_files": len(list(live.glob("data/*/*.parquet"))),
            "row_kib": first.nbytes / 1024 / max(first.num_rows, 1)}


def measure(tmp: Path, n: int) -> dict[str, float]:
    from skelpipe.synthetic import synthetic_spec, write_copies

    root = tmp / f"d{n}"
    need = BYTES_PER_EPISODE * n * 1.5
    free = shutil.disk_usage(tmp).free
    if free < need:
        raise SystemExit(f"{tmp}: {free / 2**30:.1f} GiB free, {need / 2**30:.1f} GiB needed for {n} episodes (--tmp)")
    try:
        t = time.perf_counter()
        if n:
            write_copies(root, n)
        else:
            from skelpipe.dataset import Dataset

            Dataset.create_or_open(root, synthetic_spec())
        made_s = time.perf_counter() - t
        r = run_pack(root) | packed_facts(root) | {"episodes": n, "made_s": made_s, "load": os.getloadavg()[0]}
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in r.items()}), flush=True)
    return r


def section(rows: list[dict], base: dict) -> str:
    """The docs section: table, reading and machine, from the measurements."""
    def per_ep(r: dict, key: str) -> float:
        return 1000 * (r[key] - base[key]) / r["episodes"]

    def share(r: dict) -> str:
        return f"{100 * r['cpu_s'] / r['wall_s']:.0f} %"

    body = [[f"{r['episodes']:,}", f"{r['wall_s']:,.1f}", f"{r['cpu_s']:,.1f}", f"{per_ep(r, 'wall_s'):.2f}",
             f"{per_ep(r, 'cpu_s'):.2f}", share(r), round(r["rss_mib"]), r["episodes_files"], r["data_files"],
             round(r["mib"], 1), round(r["load"], 1)] for r in rows]
    body.insert(0, ["0 (start-up)", f"{base['wall_s']:.1f}", f"{base['cpu_s']:.1f}", "", "", share(base),
                    round(base["rss_mib"]), 1, 0, round(base["mib"], 2), round(base["load"], 1)])
    shares = [r["cpu_s"] / r["wall_s"] for r in [base] + rows]
    contended = (f" During these runs the pack got as little as {100 * min(shares):.0f} % of a core (CPU / wall: other "
                 "processes ran at a higher priority), so its wall times here measure the machine's load, not the pack."
                 if min(shares) < 0.5 else "")
    big, bigger = rows[-2], rows[-1]
    ratio = bigger["rss_mib"] / big["rss_mib"]
    growth = (bigger["rss_mib"] - big["rss_mib"]) * 1024 / (bigger["episodes"] - big["episodes"])
    cpu = [per_ep(r, "cpu_s") for r in rows]
    per_file = 100 * 1024 / bigger["row_kib"]
    rolled = [r["episodes"] for r in rows if r["episodes_files"] > 1]
    fill = (f"so the first file is written between {max([r['episodes'] for r in rows if r['episodes'] < rolled[0]], default=0):,} "
            f"and {rolled[0]:,} episodes (the rise in peak RSS up to there) and its successors are filled in the "
            "same memory") if rolled else "more than any N here"
    cores = os.cpu_count()
    return "\n".join([
        "## pack at scale",
        "",
        "`skelpipe pack DATASET --quiet` of N tiny episodes (each one 64x48 H.264 frame plus its state and "
        "keypoints: a real episode written through the library, copied under N keys with its own "
        "`episode.json`), one fresh process per N (`benchmarks/pack_scale.py`). Peak RSS, CPU (user + system) "
        "and wall time are the pack process's own; the per-episode columns leave out the start-up (the pack "
        "of the empty dataset). Load: the machine's 1-minute load average after the run, on "
        f"{cores} cores.",
        "",
        table(["episodes", "wall s", "CPU s", "wall ms / episode", "CPU ms / episode", "CPU / wall", "peak RSS MiB",
               "meta/episodes files", "data files", "packed MiB", "load"], body),
        "",
        f"Peak RSS from {big['episodes']:,} to {bigger['episodes']:,} episodes: **{ratio:.2f}x** "
        f"({big['rss_mib']:.0f} -> {bigger['rss_mib']:.0f} MiB). CPU time per episode: "
        + ", ".join(f"{c:.2f} ms at {r['episodes']:,}" for c, r in zip(cpu, rows))
        + (": it does not rise with N" if cpu[-1] <= 1.25 * min(cpu) else ": it RISES with N")
        + " (the work per episode, its parsing, statistics, one parquet row group and one remuxed mp4, is the same "
        "at any N; the machine's other load moves the CPU time it takes).",
        "",
        "Reading. The pack streams (`skelpipe/dataset/pack.py`): one pass reads the episodes in order and "
        "appends each to the open data parquet, the open mp4 of each video and the open `meta/episodes` "
        "file, which rolls over by size like the data files (100 MiB of Arrow data, as LeRobot v3's writer "
        "measures a row). What memory holds beyond the start-up: the rows of the `meta/episodes` file being "
        f"filled (these episodes' statistics make rows of {bigger['row_kib']:.1f} KiB: a file holds "
        f"~{per_file:,.0f} episodes, {fill}), the open data file's row-group metadata (about 6 KiB per episode "
        "until the file closes, so a data file also rolls over at 10,000 episodes), and the episode keys "
        "(the order read from `order.json`, the packable keys and their set). Past one full `meta/episodes` "
        "file what grows with N is the keys and the allocator's spread around them: "
        f"{growth:.2f} KiB of peak RSS per added episode from {big['episodes']:,} to {bigger['episodes']:,} here. "
        "Before the pack streamed it held every episode's parsed record: 1,460 MiB at 10,000 episodes and "
        "127 KiB (5.5 ms) more per added episode (x86_64, 2 cores; issue 23): 100,000 would have taken "
        "~12.5 GiB. Wall time depends on what else runs (a load above the core count means other "
        "processes competed for the CPUs); CPU time is the pack's own cost." + contended,
        "",
        f"Machine: {machine()}; measured {datetime.date.today().isoformat()}. "
        "Run: `.venv/bin/python benchmarks/pack_scale.py`.",
    ])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000,100000", help="episode counts, comma-separated (two at least)")
    ap.add_argument("--tmp", type=Path, default=None, help="folder for the datasets (default: the system's temp)")
    ap.add_argument("--results", type=Path, default=None,
                    help="JSON-lines file: each measurement is appended, and a size already in it is not run again "
                         "(to resume, or to measure the sizes in several runs)")
    ap.add_argument("--no-write", action="store_true", help="do not update docs/benchmarks.md")
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    if len(sizes) < 2:
        ap.error("--sizes: give two counts at least")
    if args.tmp is not None:
        args.tmp.mkdir(parents=True, exist_ok=True)
    done: dict[int, dict] = {}
    if args.results is not None and args.results.is_file():
        done = {r["episodes"]: r for r in map(json.loads, args.results.read_text().splitlines()) if r}
    with tempfile.TemporaryDirectory(dir=args.tmp) as tmp:
        for n in [0] + sizes:
            if n not in done:
                done[n] = measure(Path(tmp), n)
                if args.results is not None:
                    with open(args.results, "a") as fh:
                        fh.write(json.dumps(done[n]) + "\n")
    md = section([done[n] for n in sizes], done[0])
    print(md)
    if not args.no_write:
        write_section("pack_scale", md)


if __name__ == "__main__":
    main()
