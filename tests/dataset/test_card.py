"""The dataset card (issue 23) is a ``huggingface_hub.DatasetCard``: it round-trips through
``DatasetCard(text)`` and ``DatasetCard.load`` with its data fields (license, task category, the
LeRobot tag, ``configs:``), and its ``data_files`` glob selects exactly the frame parquet files."""

from __future__ import annotations

import fnmatch
import json

from huggingface_hub import DatasetCard

from skelpipe.dataset.card import DATA_FILES, dataset_card, with_license
from skelpipe.synthetic import SyntheticEpisode, write_synthetic

FIELDS = {"license": "apache-2.0", "task_categories": ["robotics"], "tags": ["LeRobot", "skelpipe", "robot"],
          "configs": [{"config_name": "default", "data_files": "data/*/*.parquet"}]}


def test_the_packed_card_round_trips_through_dataset_card(tmp_path):
    root = write_synthetic(tmp_path / "d", [SyntheticEpisode(5, 0), SyntheticEpisode(7, 1)]).root
    path = root / "README.md"
    text = path.read_text()
    info = json.loads((root / "meta" / "info.json").read_text())
    assert text == dataset_card(info, "robot")
    for card in (DatasetCard(text), DatasetCard.load(path)):
        assert card.data.to_dict() == FIELDS
        assert str(card) == text                                    # nothing lost or reformatted
        assert f"{info['total_episodes']} episodes, {info['total_frames']} frames" in card.text
        assert json.loads(card.text.split("```json\n")[1].split("\n```")[0]) == info
    # the configs' glob picks the frame files and none of meta/'s parquet files
    files = [p.relative_to(root).as_posix() for top in ("meta", "data", "videos") for p in (root / top).rglob("*")
             if p.is_file()]
    picked = sorted(f for f in files if fnmatch.fnmatch(f, DATA_FILES))
    assert picked == sorted(f for f in files if f.startswith("data/") and f.endswith(".parquet")) and picked


def test_another_license_changes_the_license_only():
    info = {"codebase_version": "v3.0", "total_episodes": 2, "total_frames": 12, "fps": 30}
    text = dataset_card(info, "human")
    other = DatasetCard(with_license(text, "cc-by-4.0"))
    card = DatasetCard(text)
    assert other.data.to_dict() == card.data.to_dict() | {"license": "cc-by-4.0"} and other.text == card.text
    assert card.data.tags == ["LeRobot", "skelpipe", "human"]
    assert dataset_card(info, "human", license="mit") == with_license(text, "mit")
