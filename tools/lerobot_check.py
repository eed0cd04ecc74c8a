"""``make lerobot-check``: real LeRobot (0.4.4) loads skelpipe datasets with the pyav video backend.

Run with the interpreter of ``.venv-lerobot`` (see the Makefile), which has lerobot but not
skelpipe: ``python tools/lerobot_check.py DATASET...``. For every dataset it checks the frame and
episode counts, that LeRobot reads every ``meta/episodes`` file in order, keypoints and
``source_timestamp`` against the data parquet files, decoded video frames against PyAV (each
from the file and offset its episode's row names, the first frame of later video files
included), and ``delta_timestamps`` windows with their padding masks. Prints one line per check
and ``N passed, N failed``; exits 1 on any failure.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

# set before huggingface_hub is imported (it reads the variable at import), hence the late imports
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch

# torchvision from PyPI is built against a CUDA torch, so its C ops do not load beside the CPU
# torch 2.13.0; its Python parts (VideoReader's pyav backend, transforms) work. Its import registers
# a fake kernel for torchvision::nms, which needs the op's schema: declare it first.
torch.library.define("torchvision::nms", "(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")

from lerobot.datasets.lerobot_dataset import LeRobotDataset

RESULTS: list[tuple[str, bool, str]] = []


def check(name: str, ok: bool, detail: str = "") -> None:
    RESULTS.append((name, bool(ok), detail))
    print(f"{'PASS' if ok else 'FAIL'} {name}{': ' + detail if detail and not ok else ''}", flush=True)


def _frame(path: Path, index: int) -> np.ndarray:
    with av.open(str(path)) as c:
        for i, f in enumerate(c.decode(video=0)):
            if i == index:
                return f.to_ndarray(format="rgb24")
    raise IndexError(index)


def check_dataset(root: Path) -> None:
    info = json.loads((root / "meta" / "info.json").read_text())
    fps, name = info["fps"], root.name
    ds = LeRobotDataset(f"skelpipe/{name}", root=root, video_backend="pyav")
    check(f"{name}: episodes and frames", (ds.num_episodes, ds.num_frames) == (info["total_episodes"], info["total_frames"]),
          f"{ds.num_episodes}, {ds.num_frames}")
    episodes = pa.concat_tables(pq.read_table(f) for f in sorted((root / "meta" / "episodes").glob("*/*.parquet")))
    check(f"{name}: every meta/episodes file, in order", list(ds.meta.episodes["episode_index"]) == list(range(info["total_episodes"])),
          f"{len(episodes)} rows in {len(list((root / 'meta' / 'episodes').glob('*/*.parquet')))} files")
    table = pa.concat_tables(pq.read_table(f) for f in sorted((root / "data").rglob("*.parquet")))  # in index order
    kp = np.stack(table.column("observation.keypoints").to_numpy(zero_copy_only=False))
    last = min(len(ds), len(kp)) - 1
    rows = episodes.to_pylist()
    video_keys = [k for k, f in info["features"].items() if f["dtype"] == "video"]
    # besides the first, middle and last frame: the first frame of each later video file (up to 3)
    firsts = [r["dataset_from_index"] for r in rows if video_keys and r[f"videos/{video_keys[0]}/from_timestamp"] == 0
              and (r[f"videos/{video_keys[0]}/chunk_index"], r[f"videos/{video_keys[0]}/file_index"]) != (0, 0)][:3]
    for i in sorted({0, last // 2, last, *firsts}):
        item = ds[i]
        check(f"{name}[{i}]: keypoints", np.array_equal(item["observation.keypoints"].numpy(), kp[i]))
        if "source_timestamp" in table.column_names:
            got = item["source_timestamp"]
            check(f"{name}[{i}]: source_timestamp int64 exact", got.dtype == torch.int64 and
                  int(got.reshape(-1)[0]) == table.column("source_timestamp")[i].as_py(), f"{got!r}")
        for key in (k for k, f in info["features"].items() if f["dtype"] == "video"):
            img = item[key]
            h, w = info["features"][key]["shape"][:2]
            ep = next(r for r in rows if r["dataset_from_index"] <= i < r["dataset_to_index"])
            path = root / info["video_path"].format(video_key=key, chunk_index=ep[f"videos/{key}/chunk_index"],
                                                    file_index=ep[f"videos/{key}/file_index"])
            ref = _frame(path, round(ep[f"videos/{key}/from_timestamp"] * fps) + i - ep["dataset_from_index"])
            diff = float(np.abs(img.permute(1, 2, 0).numpy() * 255.0 - ref).mean())
            check(f"{name}[{i}]: {key} frame", tuple(img.shape) == (3, h, w) and diff < 1.0, f"shape {tuple(img.shape)}, diff {diff:.2f}")
    deltas = {"observation.keypoints": [-1 / fps, 0.0, 1 / fps], "observation.images.rgb": [-1 / fps, 0.0]}
    dsd = LeRobotDataset(f"skelpipe/{name}", root=root, video_backend="pyav", delta_timestamps=deltas)
    first, mid = dsd[0], dsd[last // 2]
    check(f"{name}: delta_timestamps keypoints window", tuple(mid["observation.keypoints"].shape) == (3, kp.shape[1])
          and np.array_equal(mid["observation.keypoints"].numpy(), kp[last // 2 - 1:last // 2 + 2]))
    check(f"{name}: delta_timestamps video window", tuple(mid["observation.images.rgb"].shape)[:2] == (2, 3))
    check(f"{name}: delta_timestamps padding at the episode start",
          first["observation.keypoints_is_pad"].tolist() == [True, False, False]
          and first["observation.images.rgb_is_pad"].tolist() == [True, False])


def main(paths: list[str]) -> int:
    if not paths:
        print("usage: lerobot_check.py DATASET...", file=sys.stderr)
        return 2
    for p in paths:
        try:
            check_dataset(Path(p))
        except Exception as exc:  # a loader failure is a failed check, reported
            check(f"{Path(p).name}: loads", False, f"{exc.__class__.__name__}: {exc}")
    failed = sum(not ok for _, ok, _ in RESULTS)
    print(f"{len(RESULTS) - failed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
