"""``make lerobot-check``'s multi-file dataset: a synthetic dataset packed with file size limits
scaled down so that 40 tiny episodes fill several ``meta/episodes``, data and video files in two
chunks, as a collection of 10^5 episodes does at the real limits.

    python tools/multi_file_dataset.py OUT
"""

from __future__ import annotations

import sys
from importlib import import_module
from pathlib import Path

from skelpipe.dataset import Dataset
from skelpipe.dataset.validate import validate
from skelpipe.synthetic import SyntheticEpisode, write_synthetic

#: (meta/episodes MiB of Arrow rows, data MiB, video MiB, files per chunk): ~3 episodes a file
LIMITS = (0.04, 0.012, 0.004, 8)


def main(out: Path) -> None:
    write_synthetic(out, [SyntheticEpisode(3 + i % 6, i, ("wave", "clap")[i % 2]) for i in range(40)])
    pack = import_module("skelpipe.dataset.pack")  # the module
    episodes_mb, pack.DATA_FILES_SIZE_IN_MB, pack.VIDEO_FILES_SIZE_IN_MB, pack.CHUNKS_SIZE = LIMITS
    (out / ".skelpipe" / "current").unlink()  # pack again, now into many files
    Dataset.open(out).pack(episodes_file_mb=episodes_mb)
    errors = validate(out)
    files = len(list((out / "meta" / "episodes").glob("*/*.parquet")))
    if errors or files < 5:
        raise SystemExit(f"{out}: {files} meta/episodes files; " + "; ".join(errors))
    print(f"{out}: 40 episodes in {files} meta/episodes files")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
