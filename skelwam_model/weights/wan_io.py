"""Load the official Wan2.2 DiT safetensors into the Video Expert, one to one (or from diffusers names).

Tensors are read one at a time with ``safetensors.safe_open`` and copied into the existing
parameters, so peak memory stays at one model plus one tensor. Nothing is ever downloaded.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import torch
from safetensors import safe_open
from torch import nn

from skelpipe.errors import BadInput
from skelpipe.hashing import file_sha256

#: Video-Expert tensors that are not in the Wan checkpoint (new in Skel-WAM).
NEW_VIDEO_KEYS = ("role_embedding",)

_TOP_LEVEL = (  # diffusers prefix -> original Wan prefix
    ("condition_embedder.time_embedder.linear_1.", "time_embedding.0."),
    ("condition_embedder.time_embedder.linear_2.", "time_embedding.2."),
    ("condition_embedder.time_proj.", "time_projection.1."),
    ("condition_embedder.text_embedder.linear_1.", "text_embedding.0."),
    ("condition_embedder.text_embedder.linear_2.", "text_embedding.2."),
    ("proj_out.", "head.head."),
    ("scale_shift_table", "head.modulation"),
)
_IN_BLOCK = (
    ("attn1.to_q.", "self_attn.q."), ("attn1.to_k.", "self_attn.k."), ("attn1.to_v.", "self_attn.v."),
    ("attn1.to_out.0.", "self_attn.o."), ("attn1.norm_q.", "self_attn.norm_q."),
    ("attn1.norm_k.", "self_attn.norm_k."),
    ("attn2.to_q.", "cross_attn.q."), ("attn2.to_k.", "cross_attn.k."), ("attn2.to_v.", "cross_attn.v."),
    ("attn2.to_out.0.", "cross_attn.o."), ("attn2.norm_q.", "cross_attn.norm_q."),
    ("attn2.norm_k.", "cross_attn.norm_k."),
    ("norm2.", "norm3."),                      # diffusers norm2 = the affine cross-attention norm
    ("ffn.net.0.proj.", "ffn.0."), ("ffn.net.2.", "ffn.2."),
    ("scale_shift_table", "modulation"),
)
_BLOCK = re.compile(r"^(blocks\.\d+\.)(.*)$")


def _rename(key: str, top, in_block) -> str:
    match = _BLOCK.match(key)
    if match:
        head, rest = match.groups()
        for old, new in in_block:
            if rest.startswith(old):
                return head + new + rest[len(old):]
        return key
    for old, new in top:
        if key.startswith(old):
            return new + key[len(old):]
    return key


def diffusers_to_wan_key(key: str) -> str:
    """diffusers ``WanTransformer3DModel`` key -> original Wan key (others unchanged)."""
    return _rename(key, _TOP_LEVEL, _IN_BLOCK)


def wan_to_diffusers_key(key: str) -> str:
    """Original Wan key -> diffusers key (the inverse of :func:`diffusers_to_wan_key`)."""
    flip = lambda rules: tuple((new, old) for old, new in rules)
    return _rename(key, flip(_TOP_LEVEL), flip(_IN_BLOCK))


def convert_diffusers_state_dict(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {diffusers_to_wan_key(k): v for k, v in sd.items()}


def is_diffusers_naming(keys) -> bool:
    return any(k.startswith("condition_embedder.") or ".attn1." in k for k in keys)


@dataclass
class LoadReport:
    """Outcome of a checkpoint load: what was filled, what the model lacks, what the file had extra."""

    files: list[str] = field(default_factory=list)
    naming: str = "wan"
    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)       # model keys not in the checkpoint
    new: list[str] = field(default_factory=list)           # of those, the known Skel-WAM additions
    unexpected: list[str] = field(default_factory=list)    # checkpoint keys the model has no place for

    def summary(self) -> str:
        return (f"{len(self.loaded)} loaded ({self.naming} naming), {len(self.missing)} missing "
                f"({len(self.new)} new by design), {len(self.unexpected)} unexpected")


def checkpoint_files(path: str | Path) -> list[Path]:
    """The safetensors shards of a checkpoint folder (or a single file)."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BadInput(path, "checkpoint folder does not exist")
    index = path / "diffusion_pytorch_model.safetensors.index.json"
    if index.is_file():
        try:
            weight_map = json.loads(index.read_text())["weight_map"]
        except (ValueError, KeyError) as exc:
            raise BadInput(index, f"not a safetensors index ({exc})") from None
        files = [path / name for name in sorted(set(weight_map.values()))]
        absent = [f.name for f in files if not f.is_file()]
        if absent:
            raise BadInput(path, f"shards named in the index are missing: {', '.join(absent)}")
        return files
    files = sorted(path.glob("diffusion_pytorch_model*.safetensors")) or sorted(path.glob("*.safetensors"))
    if not files:
        raise BadInput(path, "no diffusion_pytorch_model*.safetensors in this folder")
    return files


def _open(file: Path):
    try:
        return safe_open(str(file), framework="pt")
    except Exception as exc:  # safetensors raises its own error types
        raise BadInput(file, f"not a readable safetensors file ({exc})") from None


def check_wan_checkpoint(shapes: dict[str, tuple[int, ...]], path: str | Path) -> LoadReport:
    """Match a checkpoint's tensor names and shapes (headers only, no tensor is read) against a
    Video Expert's ``{name: shape}``. Raises BadInput naming the first offending tensor: a shape
    that does not fit, or a model tensor the checkpoint lacks (other than the new role embedding)."""
    files = checkpoint_files(path)
    report = LoadReport(files=[str(f) for f in files])
    for file in files:
        with _open(file) as f:
            keys = list(f.keys())
            diffusers = is_diffusers_naming(keys)
            report.naming = "diffusers" if diffusers else report.naming
            for key in keys:
                name = diffusers_to_wan_key(key) if diffusers else key
                if name not in shapes:
                    report.unexpected.append(key)
                    continue
                shape = tuple(f.get_slice(key).get_shape())
                if shape != tuple(shapes[name]):
                    raise BadInput(file, f"{key}: shape {shape} does not fit the model's "
                                         f"{tuple(shapes[name])} (wrong preset?)")
                report.loaded.append(name)
    done = set(report.loaded)
    report.missing = [k for k in shapes if k not in done]
    report.new = [k for k in report.missing if k.startswith(NEW_VIDEO_KEYS)]
    lacking = [k for k in report.missing if k not in report.new]
    if lacking:
        extra = f" (first unused checkpoint tensor: {report.unexpected[0]})" if report.unexpected else ""
        raise BadInput(Path(path), f"{lacking[0]}: the checkpoint has no such tensor{extra}; "
                                   f"{len(lacking)} of the model's tensors are missing")
    return report


@torch.no_grad()
def load_wan_checkpoint(expert: nn.Module, path: str | Path) -> LoadReport:
    """Copy a Wan2.2 DiT checkpoint (original or diffusers names, one file or shards) into
    ``expert`` (a VideoExpert) tensor by tensor, after :func:`check_wan_checkpoint` passed."""
    targets = dict(expert.state_dict(keep_vars=True))
    report = check_wan_checkpoint({k: tuple(v.shape) for k, v in targets.items()}, path)
    for file in map(Path, report.files):
        with _open(file) as f:
            diffusers = report.naming == "diffusers"
            for key in f.keys():
                name = diffusers_to_wan_key(key) if diffusers else key
                if name in targets:
                    targets[name].copy_(f.get_tensor(key))
    return report


def checkpoint_sha256(path: str | Path) -> str:
    """sha256 over the checkpoint's safetensors files (names and bytes), the identity a run records."""
    h = hashlib.sha256()
    for file in checkpoint_files(path):
        h.update(f"{file.name}:{file_sha256(file)}".encode())
    return h.hexdigest()
