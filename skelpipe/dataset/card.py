"""The dataset card ``README.md``: the front matter the Hub's LeRobot datasets carry.

Its ``configs:`` block points HF ``datasets`` (``load_dataset(DATASET)``) and the Hub viewer at
the frame parquet files only, so the meta parquet files (episodes, tasks) are not mixed in.
"""

from __future__ import annotations

import json
from typing import Any

CARD_NAME = "README.md"


def dataset_card(info: dict[str, Any], kind: str) -> str:
    """Markdown text of the card for a packed dataset whose ``meta/info.json`` is ``info``."""
    front = "\n".join([
        "---",
        "task_categories:",
        "- robotics",
        "tags:",
        "- LeRobot",
        "- skelpipe",
        f"- {kind}",
        "configs:",
        "- config_name: default",
        "  data_files: data/*/*.parquet",
        "---",
    ])
    body = (f"This {kind} dataset was written by skelpipe in the LeRobot "
            f"{info['codebase_version']} format: {info['total_episodes']} episodes, {info['total_frames']} "
            f"frames at {info['fps']} frames/s. `observation.keypoints` holds the 2.5-D hand keypoints "
            "(2 hands x 21 keypoints x (u, v, d [m], valid)); skelpipe's own metadata is in "
            "`meta/skelpipe.json`.\n\n"
            "Load it with `lerobot.datasets.lerobot_dataset.LeRobotDataset(repo_id, root=...)`, or the "
            "frames alone with `datasets.load_dataset(<this folder>)`.\n\n"
            "## meta/info.json\n\n```json\n" + json.dumps(info, indent=2) + "\n```\n")
    return front + "\n\n" + body
