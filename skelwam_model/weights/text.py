"""Text conditioning: precomputed umT5 embeddings read from a file, or a deterministic fallback.

Both return ``(B, text_len, text_dim)`` with the prompt's tokens first and zero padding after
(Wan zeroes the padding and leaves it visible to cross-attention).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Protocol

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from skelpipe.errors import BadInput


class TextEncoder(Protocol):
    text_dim: int
    text_len: int

    def encode(self, prompts: list[str]) -> torch.Tensor: ...


def prompt_key(prompt: str) -> str:
    """Stable file key of a prompt: the first 16 hex digits of its sha256."""
    return hashlib.sha256(prompt.encode("utf-8")).hexdigest()[:16]


def pad_embeddings(rows: list[torch.Tensor], text_len: int, text_dim: int) -> torch.Tensor:
    """Stack (L_i, D) embeddings into (B, text_len, D): truncate, then zero-pad."""
    out = torch.zeros(len(rows), text_len, text_dim)
    for i, row in enumerate(rows):
        n = min(text_len, row.shape[0])
        out[i, :n] = row[:n].float()
    return out


def write_precomputed(path: str | Path, prompts: list[str], embeddings: list[torch.Tensor]) -> None:
    """Write per-prompt embeddings (each (L_i, D), unpadded) to one safetensors file."""
    tensors = {prompt_key(p): e.contiguous() for p, e in zip(prompts, embeddings)}
    metadata = {prompt_key(p): p for p in prompts}
    save_file(tensors, str(path), metadata=metadata)


class PrecomputedT5:
    """umT5-XXL embeddings computed offline, one tensor per prompt in a safetensors file."""

    def __init__(self, path: str | Path, text_len: int = 128):
        self.path = Path(path)
        if not self.path.is_file():
            raise BadInput(self.path, "precomputed text-embedding file does not exist")
        try:
            with safe_open(str(self.path), framework="pt") as f:
                self._keys = set(f.keys())
                first = next(iter(self._keys), None)
                self.text_dim = int(f.get_slice(first).get_shape()[-1]) if first else 0
        except Exception as exc:
            raise BadInput(self.path, f"not a readable safetensors file ({exc})") from None
        self.text_len = text_len

    def encode(self, prompts: list[str]) -> torch.Tensor:
        """(B, text_len, text_dim) float32."""
        missing = [p for p in prompts if prompt_key(p) not in self._keys]
        if missing:
            raise BadInput(self.path, f"no embedding for prompt {missing[0]!r}; precompute it first")
        with safe_open(str(self.path), framework="pt") as f:
            rows = [f.get_tensor(prompt_key(p)) for p in prompts]
        return pad_embeddings(rows, self.text_len, self.text_dim)


class HashTextEncoder:
    """Deterministic fallback: one N(0, 1) vector per word, seeded by the word's sha256."""

    def __init__(self, text_dim: int, text_len: int):
        self.text_dim, self.text_len = text_dim, text_len

    def _word(self, word: str) -> torch.Tensor:
        seed = int(hashlib.sha256(word.encode("utf-8")).hexdigest()[:15], 16)
        return torch.randn(self.text_dim, generator=torch.Generator().manual_seed(seed))

    def encode(self, prompts: list[str]) -> torch.Tensor:
        """(B, text_len, text_dim) float32; the same prompt always gives the same embedding."""
        rows = [torch.stack([self._word(w) for w in p.lower().split()] or [torch.zeros(self.text_dim)])
                for p in prompts]
        return pad_embeddings(rows, self.text_len, self.text_dim)
