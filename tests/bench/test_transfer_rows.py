"""The diagnostic row ``cotrain_no_human``: outside the default set, trained as cotrain at 1:0, and
its paired difference table (what the human clips alone change) computed rollout for rollout."""

from __future__ import annotations

import numpy as np

from skelpipe.bench.configs import TransferConfig
from skelpipe.bench.report import aggregate, markdown_table, paired_differences, robot_missing
from skelpipe.bench.rows import DEFAULT_VARIANTS, NO_HUMAN, VARIANTS


def test_the_no_human_row_is_cotrain_at_one_to_zero_and_not_a_default(tmp_path):
    assert VARIANTS[NO_HUMAN] == ("cotrain", "skeleton", (1, 0)) and VARIANTS["cotrain"].ratio == (2, 1)
    assert NO_HUMAN not in TransferConfig(out=tmp_path).variants
    assert TransferConfig(out=tmp_path).variants == DEFAULT_VARIANTS
    assert TransferConfig(out=tmp_path, variants=f"joint,cotrain,{NO_HUMAN}").variants[-1] == NO_HUMAN


def _rollouts(policy: str, successes: dict[int, list[int]], variation: str = "workspace") -> list[dict]:
    return [{"policy": policy, "seed": s, "task": "pick_place", "variation": variation,
             "rollouts": [{"index": i, "success": bool(x), "psr": float(x)} for i, x in enumerate(xs)]}
            for s, xs in successes.items()]


def test_the_human_clips_difference_pairs_rollouts_against_the_no_human_row(tmp_path):
    cfg = TransferConfig(out=tmp_path, seeds=2, missing="pad_moved", variants=f"joint,cotrain,{NO_HUMAN}")
    rollouts = (_rollouts("joint", {0: [1, 1, 1, 0], 1: [1, 1, 0, 0]})
                + _rollouts(NO_HUMAN, {0: [1, 1, 1, 1], 1: [1, 1, 1, 0]})
                + _rollouts("cotrain", {0: [0, 1, 0, 1], 1: [0, 0, 1, 0]}))
    for p in ("joint", NO_HUMAN, "cotrain"):
        rollouts += _rollouts(p, {0: [0] * 4, 1: [0] * 4}, "pad_moved")
    human = paired_differences(cfg, rollouts, NO_HUMAN)
    assert set(human) == {"joint", "cotrain"}
    assert np.isclose(human["cotrain"]["workspace"]["mean"], 100 * (3 / 8 - 7 / 8))      # -50 points
    assert np.isclose(paired_differences(cfg, rollouts)[NO_HUMAN]["workspace"]["mean"], 100 * (7 / 8 - 5 / 8))
    assert human["cotrain"]["pad_moved"]["mean"] == 0.0
    table = aggregate(cfg, rollouts)
    results = {"table": table, "differences": paired_differences(cfg, rollouts), "differences_to_no_human": human,
               "open_loop_table": {}, "preconditions": [], "robot_missing": robot_missing(cfg, table)}
    text = markdown_table(cfg, results)
    assert "SR difference to the cotrain schedule without human clips" in text
    assert "| cotrain (robot + human 2:1) - cotrain schedule, robot clips only (1:0) | -50 " in text
