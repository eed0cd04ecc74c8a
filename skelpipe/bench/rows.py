"""The transfer benchmark's rows and runs: the learned variants, the sanity policies, the
oracle-keypoint rows, and the name of each trained run."""

from __future__ import annotations

from typing import NamedTuple


class Variant(NamedTuple):
    """How a learned row is trained: the train mode, the condition and, for cotrain, the
    robot:human clip ratio of its MoT stage."""

    mode: str
    condition: str
    ratio: tuple[int, int] = (2, 1)


#: the diagnostic row that separates the human clips' effect from the two-stage schedule's
NO_HUMAN = "cotrain_no_human"
#: variant -> how it is trained; the paper's rows (robot only, cotrain, the ablations) and one
#: diagnostic row outside the default set: cotrain's two-stage schedule without the human clips
VARIANTS: dict[str, Variant] = {
    "joint": Variant("joint", "skeleton"),
    "cotrain": Variant("cotrain", "skeleton"),
    "cotrain_keypoints": Variant("cotrain", "keypoints"),   # w/o overlay
    "cotrain_overlay": Variant("cotrain", "overlay"),       # w/o keypoints
    "cotrain_rgb": Variant("cotrain", "rgb"),               # w/o both
    NO_HUMAN: Variant("cotrain", "skeleton", (1, 0)),
}
#: the default protocol's rows
DEFAULT_VARIANTS = ("joint", "cotrain", "cotrain_keypoints", "cotrain_overlay", "cotrain_rgb")
#: non-learned sanity policies (rows of the same table)
SANITY = ("oracle", "wrong_goal", "replay", "random")
#: suffix of the rows whose run's Action Expert acts on the scripted plan's keypoints
ORACLE_KP = "_oracle_kp"


def has_keypoints(variant: str) -> bool:
    """Whether a variant's runs have keypoint streams (conditions skeleton / keypoints)."""
    from skelwam_model.modeling.config import Condition

    return Condition(VARIANTS[variant].condition).has_keypoints


def run_name(variant: str, seed: int) -> str:
    """The folder name of a variant's run for one training seed (``runs/<name>``)."""
    return f"{variant}-s{seed}"


__all__ = ["Variant", "VARIANTS", "DEFAULT_VARIANTS", "NO_HUMAN", "SANITY", "ORACLE_KP", "has_keypoints", "run_name"]
