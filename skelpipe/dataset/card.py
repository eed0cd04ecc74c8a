"""The dataset card ``README.md``: the front matter the Hub's LeRobot datasets carry, built with
``huggingface_hub.DatasetCard`` / ``DatasetCardData`` (so the Hub, ``datasets`` and
``DatasetCard.load`` read back exactly the fields written here).

Its ``configs:`` block points HF ``datasets`` (``load_dataset(DATASET)``) and the Hub viewer at
the frame parquet files only, so the meta parquet files (episodes, tasks) are not mixed in. The
license is the Hub id :data:`DEFAULT_LICENSE` (LeRobot's default too); ``skelpipe push --license``
publishes under another one.
"""

from __future__ import annotations

import json
from typing import Any

CARD_NAME = "README.md"
#: the Hub license id of skelpipe's card (LeRobot's ``push_to_hub`` default); ``push --license`` changes it
DEFAULT_LICENSE = "apache-2.0"
#: the frame parquet files (the meta ones under meta/ are not rows of the dataset)
DATA_FILES = "data/*/*.parquet"


def card_data(kind: str, license: str = DEFAULT_LICENSE):
    """The card's front matter (``DatasetCardData``): license, task category, tags, ``configs:``."""
    from huggingface_hub import DatasetCardData

    return DatasetCardData(license=license, task_categories=["robotics"], tags=["LeRobot", "skelpipe", kind],
                           configs=[{"config_name": "default", "data_files": DATA_FILES}])


def dataset_card(info: dict[str, Any], kind: str, license: str = DEFAULT_LICENSE) -> str:
    """Markdown text of the card for a packed dataset whose ``meta/info.json`` is ``info``."""
    from huggingface_hub import DatasetCard

    body = (f"This {kind} dataset was written by skelpipe in the LeRobot "
            f"{info['codebase_version']} format: {info['total_episodes']} episodes, {info['total_frames']} "
            f"frames at {info['fps']} frames/s. `observation.keypoints` holds the 2.5-D hand keypoints "
            "(2 hands x 21 keypoints x (u, v, d [m], valid)); skelpipe's own metadata is in "
            "`meta/skelpipe.json`.\n\n"
            "Load it with `lerobot.datasets.lerobot_dataset.LeRobotDataset(repo_id, root=...)`, or the "
            "frames alone with `datasets.load_dataset(<this folder>)`.\n\n"
            "## meta/info.json\n\n```json\n" + json.dumps(info, indent=2) + "\n```\n")
    card = DatasetCard(f"---\n{card_data(kind, license).to_yaml()}\n---\n\n{body}")
    return str(card)


def with_license(text: str, license: str) -> str:
    """A card's text with its front matter's license set to the Hub id ``license`` (the rest kept)."""
    from huggingface_hub import DatasetCard

    card = DatasetCard(text)
    card.data.license = license
    return str(card)
