"""Where a run's weights start: ``--init wan2.2=DIR`` (a local Wan2.2-TI2V-5B DiT folder, original
or diffusers names) or ``--init RUN_DIR`` (the MoT of another training run).

- wan2.2: the Video Expert is loaded one to one, the Keypoint Expert is interpolated from it
  (:mod:`skelwam_model.weights.init_interp`), the Action Expert's frozen P_v copy is refreshed; the
  Action Expert itself keeps its initialisation.
- run: the source run's MoT (Video and Keypoint Expert) is copied; the Action Expert starts
  fresh with P_v copied from that MoT (e.g. a cotrained MoT into a new ``--mode action`` stage).

:func:`check_init` matches names and shapes from file headers against a model built on the
``meta`` device (no weights allocated) before a run folder is written; :func:`apply_init` then
loads. A mismatch is a one-line BadInput naming the first offending tensor.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import safe_open

from skelpipe.errors import BadConfig, BadInput
from skelpipe.hashing import file_sha256

from ..modeling.config import SkelWAMConfig
from ..modeling.model import SkelWAM
from ..weights.wan_io import check_wan_checkpoint, checkpoint_sha256

WAN_PREFIX = "wan2.2="


@dataclass(frozen=True)
class InitSource:
    """kind: "wan2.2" or "run"; path: the checkpoint folder / file or the run folder."""

    kind: str
    path: Path

    @staticmethod
    def parse(text: str) -> InitSource:
        """``wan2.2=DIR`` or a training-run folder."""
        if text.startswith(WAN_PREFIX):
            return InitSource("wan2.2", Path(text[len(WAN_PREFIX):]))
        path = Path(text)
        if not (path / "run.json").is_file():
            raise BadConfig(path, "init: expected wan2.2=DIR (a Wan2.2 DiT folder) or a training-run "
                                  "folder with run.json")
        return InitSource("run", path)

    def run_weights(self) -> Path:
        """The source run's final weights, else its latest checkpoint."""
        from ..weights.checkpoints import latest_checkpoint
        weights = self.path / "model.safetensors"
        if weights.is_file():
            return weights
        ckpt = latest_checkpoint(self.path)
        if ckpt is None:
            raise BadInput(self.path, "init: the run has no trained weights yet")
        return ckpt / "model.safetensors"

    def run_info(self) -> dict:
        return json.loads((self.path / "run.json").read_text())


def _shapes(module: torch.nn.Module) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in module.state_dict().items()}


def check_init(source: InitSource, model_cfg: SkelWAMConfig) -> dict:
    """Check the source fits a model of ``model_cfg``; returns what run.json records:
    {"kind", "path", "sha256", "summary"}."""
    with torch.device("meta"):
        model = SkelWAM(model_cfg)
    if source.kind == "wan2.2":
        report = check_wan_checkpoint(_shapes(model.mot.video), source.path)
        return {"kind": source.kind, "path": str(source.path.resolve()), "sha256": checkpoint_sha256(source.path),
                "summary": report.summary()}
    weights = source.run_weights()
    want = {f"mot.{k}": v for k, v in _shapes(model.mot).items()}
    with safe_open(str(weights), framework="pt") as f:
        have = {k: tuple(f.get_slice(k).get_shape()) for k in f.keys() if k.startswith("mot.")}
    for key, shape in want.items():
        if key not in have:
            raise BadInput(weights, f"{key}: the source run has no such tensor (other condition or preset?)")
        if have[key] != shape:
            raise BadInput(weights, f"{key}: shape {have[key]} does not fit the model's {shape} (other preset?)")
    extra = sorted(set(have) - set(want))
    if extra:
        raise BadInput(weights, f"{extra[0]}: the model has no such tensor (the source run has keypoint "
                                "streams this condition lacks?)")
    return {"kind": source.kind, "path": str(source.path.resolve()), "sha256": file_sha256(weights),
            "summary": f"{len(want)} MoT tensors from {weights}"}


@torch.no_grad()
def apply_init(model: SkelWAM, source: InitSource) -> str:
    """Load the source into ``model`` (see the module docstring); returns a one-line summary."""
    if source.kind == "wan2.2":
        reports = model.load_wan(source.path)
        interp = reports["interpolation"]
        return reports["load"].summary() + ("" if interp is None else f"; keypoint expert {interp.summary()}")
    weights = source.run_weights()
    with safe_open(str(weights), framework="pt") as f:
        mot = {k[len("mot."):]: f.get_tensor(k) for k in f.keys() if k.startswith("mot.")}
    model.mot.load_state_dict(mot)
    model.action_expert.copy_video_projection(model.mot.video.patch_embedding)
    return f"MoT from {weights}"
