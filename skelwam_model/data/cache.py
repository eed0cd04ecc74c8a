"""Content-keyed caches of the frozen encoders: VAE latents of video clips, text embeddings.

The video is the run condition's (``Condition.video_feature``): the overlay, or the raw RGB
for the ablations without overlay.

The training loop only reads these caches; it never runs the VAE or the text encoder.

Layout (default ``DATASET/.skelpipe/cache``, or any folder given as ``cache_dir``)::

    latents/<key>.safetensors   one file per episode: latents (N, C, F', H', W'),
                                latent_valid (N, F') uint8, anchors (N,) int64
    text/<key>.safetensors      one file per prompt: embedding (text_len, text_dim)

A latent key is the sha256 of (the episode's video bytes (overlay or RGB), the VAE's weights, the clip
geometry, the anchor stride, the storage dtype, the cache version); a text key of (the encoder
identity, the prompt). Anything that changes the result changes the key, so a stale entry is
never read; files are written under a temporary name and renamed into place.
"""

from __future__ import annotations

import hashlib
import os
import uuid
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from skelpipe.dataset.reader import DatasetReader
from skelpipe.dataset.schema import OVERLAY_FEATURE, WORK_DIR
from skelpipe.errors import BadConfig, BadInput
from skelpipe.hashing import canonical_json, file_sha256

from ..modeling.config import ClipConfig
from ..weights.text import HashTextEncoder, PrecomputedT5
from ..weights.vae import TinyVideoVAE, WanVAE, frames_to_tensor, is_vae_dir, load_trained_vae, resize_frame
from .clips import clip_frame_indices, episode_task, latent_valid_from_frames
from .encoders import EncoderSpec
from .timebase import control_length, iter_resampled, nearest_frames, needs_resampling

CACHE_VERSION = 1
_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}


def state_dict_digest(module: torch.nn.Module) -> str:
    """sha256 over a module's tensors (names, shapes, dtypes, bytes)."""
    h = hashlib.sha256()
    for name, t in sorted(module.state_dict().items()):
        t = t.detach().cpu().contiguous()
        h.update(f"{name}:{tuple(t.shape)}:{t.dtype}".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def build_vae(spec: EncoderSpec, latent_channels: int) -> tuple[torch.nn.Module, str]:
    """The frozen VAE (eval, no grad) and its identity string."""
    if spec.vae == "tiny":
        vae = TinyVideoVAE.seeded(latent_channels, spec.vae_seed).requires_grad_(False)
        return vae, "tiny:" + state_dict_digest(vae)
    folder = Path(spec.vae)
    if is_vae_dir(folder):                     # a `skelpipe train-vae` folder: the trained tiny VAE
        vae = load_trained_vae(folder, latent_channels)
        return vae, "tiny:" + state_dict_digest(vae)
    vae = WanVAE.from_local(folder)
    if vae.latent_channels != latent_channels:
        raise BadConfig(folder, f"vae: {vae.latent_channels} latent channels, the preset needs {latent_channels}")
    cfg_file = folder / "vae" / "config.json" if (folder / "vae" / "config.json").is_file() else folder / "config.json"
    h = hashlib.sha256(cfg_file.read_bytes())
    for w in sorted(cfg_file.parent.glob("*.safetensors")):  # size + both ends: cheap and content-tied
        with open(w, "rb") as fh:
            h.update(f"{w.name}:{w.stat().st_size}".encode() + fh.read(1 << 20))
            fh.seek(max(0, w.stat().st_size - (1 << 20)))
            h.update(fh.read())
    return vae, "wan:" + h.hexdigest()


def build_text_encoder(spec: EncoderSpec, text_dim: int, text_len: int):
    """The text encoder and its identity string."""
    if spec.text_embeddings is None:
        return HashTextEncoder(text_dim, text_len), f"hash:{text_dim}:{text_len}"
    enc = PrecomputedT5(spec.text_embeddings, text_len)
    if enc.text_dim != text_dim:
        raise BadConfig(spec.text_embeddings, f"text_embeddings: width {enc.text_dim}, the preset needs {text_dim}")
    return enc, f"t5:{file_sha256(spec.text_embeddings)}:{text_len}"


# ---- pure window arithmetic --------------------------------------------------------------------

def iter_clip_windows(frames: Iterator[np.ndarray], length: int, clip: ClipConfig,
                      anchor_stride: int = 1) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Stream an episode's frames once and yield every clip window in anchor order.

    Yields (anchor, (T, h, w, 3) uint8 frames at anchor + s i, (T,) bool valid); frames past
    the episode end are black and invalid. Holds only s (T - 1) + 1 frames at a time.
    """
    span = clip.stride * (clip.num_frames - 1) + 1
    buffer: deque[np.ndarray] = deque(maxlen=span)
    first_index = 0            # episode index of buffer[0]
    next_anchor = 0

    def window(anchor: int) -> tuple[int, np.ndarray, np.ndarray]:
        idx = clip_frame_indices(anchor, clip)
        valid = idx < length
        black = np.zeros_like(buffer[0])
        out = np.stack([buffer[i - first_index] if ok else black for i, ok in zip(idx, valid)])
        return anchor, out, valid

    count = 0
    for frame in frames:
        if len(buffer) == span:
            first_index += 1
        buffer.append(np.asarray(frame))
        count += 1
        anchor = count - span
        if anchor >= 0 and anchor == next_anchor:
            yield window(anchor)
            next_anchor += anchor_stride
    if count != length:
        raise BadInput(None, f"video has {count} frames, the episode {length}")
    while next_anchor < length:
        yield window(next_anchor)
        next_anchor += anchor_stride


# ---- the caches -------------------------------------------------------------------------------

def cache_dir_for(dataset: Path, cache_dir: Path | None = None) -> Path:
    """``DATASET/.skelpipe/cache``, or a per-dataset folder under a shared ``cache_dir``."""
    if cache_dir is None:
        return Path(dataset) / WORK_DIR / "cache"
    slug = hashlib.sha256(str(Path(dataset).resolve()).encode()).hexdigest()[:8]
    return Path(cache_dir) / f"{Path(dataset).name}-{slug}"


def episode_video_digest(reader: DatasetReader, ep: int, key: str) -> str:
    """sha256 of the episode's video bytes (its own mp4 in the work area, else packed file + window)."""
    eps = reader.skelpipe.get("episodes", [])
    if ep < len(eps):
        own = reader.root / WORK_DIR / "episodes" / eps[ep]["key"] / f"{key}.mp4"
        if own.is_file():
            return file_sha256(own)
    first, count = reader.video_window(ep, key)
    return hashlib.sha256(f"{file_sha256(reader.video_file(ep, key))}:{first}:{count}".encode()).hexdigest()


def latent_key(video_digest: str, vae_id: str, clip: ClipConfig, anchor_stride: int, dtype: str,
               fps: float | None = None) -> str:
    """fps: the dataset's frame rate, keyed when it differs from the control rate (resampled)."""
    geometry = {"num_frames": clip.num_frames, "stride": clip.stride, "image_size": list(clip.image_size),
                "vae_temporal": clip.vae_temporal, "vae_spatial": clip.vae_spatial}
    if fps is not None and needs_resampling(fps, clip.control_hz):
        geometry |= {"fps": float(fps), "control_hz": float(clip.control_hz)}
    return hashlib.sha256(canonical_json({"video": video_digest, "vae": vae_id, "clip": geometry,
                                          "anchor_stride": anchor_stride, "dtype": dtype,
                                          "version": CACHE_VERSION}).encode()).hexdigest()


def text_key(encoder_id: str, prompt: str) -> str:
    return hashlib.sha256(canonical_json({"encoder": encoder_id, "prompt": prompt,
                                          "version": CACHE_VERSION}).encode()).hexdigest()


def _atomic_save(tensors: dict[str, torch.Tensor], path: Path, metadata: dict[str, str]) -> None:
    """Save under a temporary name and rename. The metadata is one key, ``skelpipe`` (canonical
    JSON): safetensors writes a map of several keys in the process's hash order, which would make
    the same cache entry differ in bytes from run to run."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp),
                  metadata={"skelpipe": canonical_json(metadata)})
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@torch.no_grad()
def encode_episode(vae, frames: Iterator[np.ndarray], length: int, clip: ClipConfig, anchor_stride: int = 1,
                   batch: int = 8, dtype: torch.dtype = torch.float32) -> dict[str, torch.Tensor]:
    """Latents of every clip window of one episode (streams the frames once).

    Returns latents (N, C, F', H', W') in ``dtype``, latent_valid (N, F') uint8, anchors (N,) int64.
    """
    lat, valid, anchors, pending = [], [], [], []

    def flush() -> None:
        x = torch.cat([frames_to_tensor(w) for _, w, _ in pending])          # (b, 3, T, h, w)
        lat.append(vae.encode(x).to(dtype))
        for a, _, v in pending:
            anchors.append(a)
            valid.append(latent_valid_from_frames(v, clip.vae_temporal))
        pending.clear()

    sized = (resize_frame(f, clip.image_size) for f in frames)
    for item in iter_clip_windows(sized, length, clip, anchor_stride):
        pending.append(item)
        if len(pending) == batch:
            flush()
    if pending:
        flush()
    return {"latents": torch.cat(lat), "latent_valid": torch.from_numpy(np.stack(valid).astype(np.uint8)),
            "anchors": torch.tensor(anchors, dtype=torch.int64)}


@dataclass(frozen=True)
class EncodeReport:
    dataset: Path
    episodes: int
    encoded: int
    prompts: int
    cache_dir: Path


class DatasetCache:
    """The latent and text caches of one dataset for one (VAE, text encoder, clip geometry)."""

    def __init__(self, dataset: Path, clip: ClipConfig, vae_id: str, text_id: str, anchor_stride: int = 1,
                 latent_dtype: str = "float32", cache_dir: Path | None = None, video_key: str = OVERLAY_FEATURE):
        self.dataset = Path(dataset)
        self.reader = DatasetReader(self.dataset)
        if video_key not in self.reader.video_keys:
            hint = f"; run `skelpipe render-overlay {self.dataset}` first" if video_key == OVERLAY_FEATURE else ""
            raise BadInput(self.dataset, f"has no video {video_key!r}{hint}")
        self.clip, self.vae_id, self.text_id = clip, vae_id, text_id
        self.anchor_stride, self.latent_dtype, self.video_key = anchor_stride, latent_dtype, video_key
        self.root = Path(cache_dir) if cache_dir is not None else cache_dir_for(self.dataset)
        self._handles: dict[int, object] = {}
        self._text: dict[str, torch.Tensor] = {}
        self._paths: dict[int, Path] = {}

    def latent_path(self, ep: int) -> Path:
        if ep not in self._paths:
            digest = episode_video_digest(self.reader, ep, self.video_key)
            key = latent_key(digest, self.vae_id, self.clip, self.anchor_stride, self.latent_dtype, self.reader.fps)
            self._paths[ep] = self.root / "latents" / f"{key}.safetensors"
        return self._paths[ep]

    def control_frames(self, ep: int) -> tuple[int, Iterator[np.ndarray]]:
        """(control steps, streamed video frames at the control rate: nearest source frame)."""
        length = int(self.reader.episodes[ep]["length"])
        fps, hz = self.reader.fps, self.clip.control_hz
        frames = self.reader.iter_video(ep, self.video_key)
        if not needs_resampling(fps, hz):
            return length, frames
        steps = control_length(length, fps, hz)
        return steps, iter_resampled(frames, nearest_frames(steps, fps, hz, length))

    def text_path(self, prompt: str) -> Path:
        return self.root / "text" / f"{text_key(self.text_id, prompt)}.safetensors"

    def missing(self, episodes: Sequence[int] | None = None) -> tuple[list[int], list[str]]:
        """Episodes (of ``episodes``, default all) without cached latents and their prompts without
        cached embeddings."""
        episodes = range(self.reader.num_episodes) if episodes is None else episodes
        return [e for e in episodes if not self.latent_path(e).is_file()], self.missing_prompts(episodes)

    def missing_prompts(self, episodes: Sequence[int] | None = None) -> list[str]:
        """The prompts of ``episodes`` (default all) without cached embeddings, sorted."""
        episodes = range(self.reader.num_episodes) if episodes is None else episodes
        prompts = sorted({episode_task(self.reader, e) for e in episodes})
        return [p for p in prompts if not self.text_path(p).is_file()]

    def encode(self, vae, text_encoder, batch: int = 8, progress=None,
               episodes: Sequence[int] | None = None) -> EncodeReport:
        """Fill what is missing (of ``episodes``, default all): stream each uncached episode's video
        once through the VAE."""
        eps, prompts = self.missing(episodes)
        for ep in eps:
            self.encode_episode(vae, ep, batch)
            if progress is not None:
                progress()
        self.encode_prompts(text_encoder, prompts)
        return EncodeReport(self.dataset, self.reader.num_episodes, len(eps), len(prompts), self.root)

    def encode_episode(self, vae, ep: int, batch: int = 8, path: Path | None = None) -> Path:
        """Encode episode ``ep``'s clip windows and save them (atomically) to ``path`` (default:
        :meth:`latent_path`, which hashes the episode's video; give it when already known)."""
        length, frames = self.control_frames(ep)
        out = encode_episode(vae, frames, length, self.clip, self.anchor_stride, batch, _DTYPES[self.latent_dtype])
        path = self.latent_path(ep) if path is None else path
        _atomic_save(out, path, {"dataset": str(self.dataset), "episode": str(ep), "vae": self.vae_id})
        return path

    def encode_prompts(self, text_encoder, prompts: Sequence[str]) -> None:
        """Embed and save ``prompts`` (atomically, one file each)."""
        if prompts:
            emb = text_encoder.encode(list(prompts))
            for p, e in zip(prompts, emb):
                _atomic_save({"embedding": e}, self.text_path(p), {"prompt": p, "encoder": self.text_id})

    # ---- reads (training) ----------------------------------------------------------------------
    def latents(self, ep: int, anchor: int) -> tuple[np.ndarray, np.ndarray]:
        """((C, F', H', W') float32 latents, (F',) bool validity) of the clip at ``anchor``."""
        if anchor % self.anchor_stride:
            raise ValueError(f"anchor {anchor} is not on the cached anchor stride {self.anchor_stride}")
        handle = self._handles.get(ep)
        if handle is None:
            path = self.latent_path(ep)
            if not path.is_file():
                raise BadInput(self.dataset, f"episode {ep} has no cached latents; run `skelpipe encode`")
            handle = self._handles[ep] = safe_open(str(path), framework="pt")
        i = anchor // self.anchor_stride
        return (handle.get_slice("latents")[i].float().numpy(),
                handle.get_slice("latent_valid")[i].numpy().astype(bool))

    def text(self, prompts: list[str]) -> torch.Tensor:
        """(B, text_len, text_dim) float32 cached embeddings."""
        rows = []
        for p in prompts:
            if p not in self._text:
                path = self.text_path(p)
                if not path.is_file():
                    raise BadInput(self.dataset, f"prompt {p!r} has no cached embedding; run `skelpipe encode`")
                with safe_open(str(path), framework="pt") as f:
                    self._text[p] = f.get_tensor("embedding").float()
            rows.append(self._text[p])
        return torch.stack(rows)

    def __getstate__(self):  # loader workers reopen files themselves
        state = dict(self.__dict__)
        state["_handles"] = {}
        return state


def encode_datasets(datasets: list[Path], clip: ClipConfig, latent_channels: int, text_dim: int, text_len: int,
                    spec: EncoderSpec, anchor_stride: int = 1, cache_dir: Path | None = None,
                    device: str | torch.device = "cpu", progress=None,
                    video_key: str = OVERLAY_FEATURE) -> list[EncodeReport]:
    """Fill the caches of ``datasets`` for one clip geometry and encoder pair (what training reads);
    ``video_key``: the video encoded (``Condition.video_feature``: overlay or raw RGB)."""
    vae, vae_id = vae_on_device(spec, latent_channels, device)
    text, text_id = build_text_encoder(spec, text_dim, text_len)
    reports = []
    for root in datasets:
        cache = DatasetCache(root, clip, vae_id, text_id, anchor_stride, spec.latent_dtype,
                             cache_dir_for(root, cache_dir), video_key)
        reports.append(cache.encode(vae, text, progress=progress))
    return reports


def vae_on_device(spec: EncoderSpec, latent_channels: int, device: str | torch.device = "cpu"):
    """(the frozen VAE on ``device``, fed CPU tensors and returning CPU latents; its identity)."""
    vae, vae_id = build_vae(spec, latent_channels)
    return _OnDevice(vae.to(device), torch.device(device)), vae_id


class _OnDevice:
    """Feeds a VAE on ``device`` from CPU tensors; returns CPU latents."""

    def __init__(self, vae, device):
        self.vae, self.device = vae, device

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.vae.encode(x.to(self.device)).cpu()
