"""The transfer benchmark's rows and runs: the learned variants, the sanity policies, the
oracle-keypoint rows, and the name of each trained run."""

from __future__ import annotations

#: variant -> (train mode, condition); the paper's rows: robot only, cotrain, and the ablations
VARIANTS: dict[str, tuple[str, str]] = {
    "joint": ("joint", "skeleton"),
    "cotrain": ("cotrain", "skeleton"),
    "cotrain_keypoints": ("cotrain", "keypoints"),   # w/o overlay
    "cotrain_overlay": ("cotrain", "overlay"),       # w/o keypoints
    "cotrain_rgb": ("cotrain", "rgb"),               # w/o both
}
#: non-learned sanity policies (rows of the same table)
SANITY = ("oracle", "wrong_goal", "replay", "random")
#: suffix of the rows whose run's Action Expert acts on the scripted plan's keypoints
ORACLE_KP = "_oracle_kp"


def has_keypoints(variant: str) -> bool:
    """Whether a variant's runs have keypoint streams (conditions skeleton / keypoints)."""
    from skelwam_model.modeling.config import Condition

    return Condition(VARIANTS[variant][1]).has_keypoints


def run_name(variant: str, seed: int) -> str:
    """The folder name of a variant's run for one training seed (``runs/<name>``)."""
    return f"{variant}-s{seed}"


__all__ = ["VARIANTS", "SANITY", "ORACLE_KP", "has_keypoints", "run_name"]
