"""Training-run files: atomic checkpoints (model + AdamW state in safetensors, state.json) and loading
a trained model back from a run folder."""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file
from torch import nn

from skelpipe.dataset.files import atomic_write_text as atomic_text
from skelpipe.errors import BadInput

from ..modeling.config import (
    ActionExpertConfig,
    ClipConfig,
    Condition,
    FlowConfig,
    KeypointExpertConfig,
    SkelWAMConfig,
    VideoExpertConfig,
    VideoTimeAnchor,
)
from ..modeling.model import SkelWAM
from ..training.distributed import Dist


def _tuples(obj: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in obj.items()}


def model_config_from_json(obj: dict) -> SkelWAMConfig:
    """run.json["model"] -> SkelWAMConfig (runs written before conditions existed are ``skeleton``;
    before the keypoint look-ahead, with the paper's mask)."""
    action = _tuples(obj["action"])
    action["video_time_anchor"] = VideoTimeAnchor(action["video_time_anchor"])
    return SkelWAMConfig(clip=ClipConfig(**_tuples(obj["clip"])), video=VideoExpertConfig(**_tuples(obj["video"])),
                         keypoint=KeypointExpertConfig(**_tuples(obj["keypoint"])),
                         action=ActionExpertConfig(**action), flow=FlowConfig(**_tuples(obj["flow"])),
                         condition=Condition(obj.get("condition", Condition.SKELETON.value)))


def run_condition(info: dict) -> Condition:
    """The condition a run was trained with (run.json["config"]["condition"]; default skeleton)."""
    return Condition(info.get("config", {}).get("condition", Condition.SKELETON.value))


def _full_state(module: nn.Module, optimizer: torch.optim.Optimizer | None):
    from torch.distributed.checkpoint.state_dict import StateDictOptions, get_state_dict
    return get_state_dict(module, optimizer or [], options=StateDictOptions(full_state_dict=True, cpu_offload=True))


def _strip(sd: dict[str, torch.Tensor], prefix: str = "model.") -> dict[str, torch.Tensor]:
    return {k[len(prefix):] if k.startswith(prefix) else k: v for k, v in sd.items()}


def save_optimizer(path: Path, osd: dict) -> None:
    """AdamW state (FQN-keyed, from get_state_dict) as safetensors + param groups in metadata."""
    tensors = {f"{fqn}::{name}": t.detach().cpu().contiguous()
               for fqn, st in osd["state"].items() for name, t in st.items() if torch.is_tensor(t)}
    groups = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()} for g in osd["param_groups"]]
    save_file(tensors, str(path), metadata={"param_groups": json.dumps(groups)})


def load_optimizer(path: Path) -> dict:
    """The AdamW state written by :func:`save_optimizer`; BadInput when missing or corrupt."""
    state: dict[str, dict[str, torch.Tensor]] = {}
    try:
        with safe_open(str(path), framework="pt") as f:
            groups = json.loads(f.metadata()["param_groups"])
            for key in f.keys():
                fqn, name = key.split("::")
                state.setdefault(fqn, {})[name] = f.get_tensor(key)
    except FileNotFoundError:
        raise BadInput(path, "optimizer state not found (deleted?)") from None
    except (OSError, SafetensorError, KeyError, TypeError, ValueError) as exc:
        raise BadInput(path, f"unreadable or truncated optimizer state ({exc.__class__.__name__})") from None
    for g in groups:
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
    return {"state": state, "param_groups": groups}


def write_checkpoint(run: Path, step: int, module: nn.Module, optimizer, state: dict, d: Dist) -> Path | None:
    """Write ``checkpoints/step_N`` atomically (all ranks gather, rank 0 writes)."""
    msd, osd = _full_state(module, optimizer)
    if not d.main:
        return None
    final = run / "checkpoints" / f"step_{step:07d}"
    tmp = final.with_name(f".{final.name}.{uuid.uuid4().hex[:8]}.tmp")
    tmp.mkdir(parents=True)
    save_file({k: v.contiguous() for k, v in _strip(msd).items()}, str(tmp / "model.safetensors"))
    save_optimizer(tmp / "optimizer.safetensors", osd)
    (tmp / "state.json").write_text(json.dumps(state, indent=2) + "\n")
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    atomic_text(run / "checkpoints" / "latest", final.name + "\n")
    return final


def latest_checkpoint(run: Path) -> Path | None:
    latest = run / "checkpoints" / "latest"
    if not latest.is_file():
        return None
    path = run / "checkpoints" / latest.read_text().strip()
    return path if (path / "state.json").is_file() else None


def _read_json(path: Path, what: str) -> object:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BadInput(path, f"unreadable {what} ({exc.__class__.__name__})") from None


def read_run_info(run: Path) -> dict:
    """A run's ``run.json``; BadInput when it is missing, not JSON or not a run description."""
    info_path = Path(run) / "run.json"
    if not info_path.is_file():
        raise BadInput(run, "is not a training run (no run.json)")
    info = _read_json(info_path, "run description")
    if not isinstance(info, dict) or not isinstance(info.get("model"), dict):
        raise BadInput(info_path, "not a skelwam run description (no 'model' section)")
    return info


def read_checkpoint_state(ckpt: Path) -> dict:
    """A checkpoint's ``state.json`` (step, stage, RNG); BadInput when unreadable or without a step."""
    path = Path(ckpt) / "state.json"
    state = _read_json(path, "checkpoint state")
    if not isinstance(state, dict) or not isinstance(state.get("step"), int):
        raise BadInput(path, "not a checkpoint state (no integer 'step')")
    return state


def load_weights(path: Path) -> dict[str, torch.Tensor]:
    """A safetensors state dict; BadInput when the file is missing, truncated or corrupt."""
    try:
        return load_file(str(path))
    except FileNotFoundError:
        raise BadInput(path, "checkpoint weights not found (deleted?)") from None
    except (OSError, SafetensorError) as exc:
        text = " ".join(str(exc).split())[:120]
        raise BadInput(path, f"unreadable or truncated checkpoint weights ({text})") from None


def load_model(run: Path, weights: Path | None = None, device="cpu") -> tuple[SkelWAM, dict]:
    """The trained model of a run (final weights, else the latest checkpoint) and its run.json."""
    run = Path(run)
    info = read_run_info(run)
    if weights is None:
        weights = run / "model.safetensors"
        if not weights.is_file():
            ckpt = latest_checkpoint(run)
            if ckpt is None:
                raise BadInput(run, "has no trained weights yet (no model.safetensors, no checkpoint)")
            weights = ckpt / "model.safetensors"
    try:
        model = SkelWAM(model_config_from_json(info["model"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInput(run / "run.json", f"model section unusable ({exc.__class__.__name__}: {exc})") from None
    try:
        model.load_state_dict(load_weights(weights))
    except RuntimeError as exc:
        raise BadInput(weights, f"weights do not match the run's model ({' '.join(str(exc).split())[:120]})") from None
    return model.to(device).eval(), info
