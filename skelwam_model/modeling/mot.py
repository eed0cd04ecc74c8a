"""The Video-Keypoint Mixture-of-Transformers: four streams, one joint masked attention per layer.

Joint sequence (expert-contiguous): ``[v^n, v^c | k^h, k^n]``, or ``[v^n]`` alone when the
config's condition has no keypoint streams (then there is no Keypoint Expert at all). Each layer: per-expert adaLN and
q/k/v with RoPE -> one attention over all tokens with the stream mask -> per-expert output
projection, text cross-attention (video only) and FFN. ``run`` also takes cached K/V of streams
computed earlier (k^h, v^c never depend on noisy tokens), which gives exact caching at inference.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from .blocks import attention
from .config import SkelWAMConfig
from .experts import KP_HISTORY_ROLE, KP_NOISY_ROLE, VIDEO_COND_ROLE, VIDEO_NOISY_ROLE, KeypointExpert, VideoExpert
from .masks import GROUP_1, GROUP_2, Stream, TokenMeta, stream_mask, stream_meta
from .rope import keypoint_positions, rope_cos_sin, video_positions


@dataclass(frozen=True)
class TokenSet:
    """The tokens of one or more streams of one expert, with everything a layer needs.

    x: (B, N, D); t_emb: (B, N, D); t_mod: (B, N, 6, D); cos/sin: (N, head_dim/2); meta: N tokens.
    """

    x: torch.Tensor
    t_emb: torch.Tensor
    t_mod: torch.Tensor
    cos: torch.Tensor
    sin: torch.Tensor
    meta: TokenMeta

    @staticmethod
    def cat(parts: list[TokenSet]) -> TokenSet:
        return TokenSet(*(torch.cat([getattr(p, f) for p in parts], dim=d) for f, d in
                          (("x", 1), ("t_emb", 1), ("t_mod", 1), ("cos", 0), ("sin", 0))),
                        TokenMeta.cat([p.meta for p in parts]))


@dataclass(frozen=True)
class KVCache:
    """Per-layer keys and values of tokens computed once (each (B, N, heads, head_dim))."""

    keys: tuple[torch.Tensor, ...]
    values: tuple[torch.Tensor, ...]
    meta: TokenMeta


@dataclass(frozen=True)
class MoTInputs:
    """One batch for the MoT. Times are t = 1000 * tau; anchors already carry clean values, t = 0.

    video_noisy, video_cond: (B, C, F', H', W') latents; video_noisy_t, video_cond_t: (B, F');
    kp_history: (B, H, 2, 21, 4); kp_noisy: (B, T, 2, 21, 4); kp_noisy_t: (B, T);
    text: (B, L, text_dim) zero-padded T5 embeddings. Without keypoint streams only
    ``video_noisy``, ``video_noisy_t`` and ``text`` are read (the rest may be None).
    """

    video_noisy: torch.Tensor
    video_noisy_t: torch.Tensor
    text: torch.Tensor
    video_cond: torch.Tensor | None = None
    video_cond_t: torch.Tensor | None = None
    kp_history: torch.Tensor | None = None
    kp_noisy: torch.Tensor | None = None
    kp_noisy_t: torch.Tensor | None = None


@dataclass(frozen=True)
class MoTOutputs:
    """Velocities: video (B, C, F', H', W') on v^n, keypoints (B, T, 2, 21, 4) on k^n (None
    without keypoint streams)."""

    video: torch.Tensor
    keypoints: torch.Tensor | None


class MoT(nn.Module):
    """Video Expert + Keypoint Expert sharing one masked attention per layer (``keypoint`` is
    None when the condition has no keypoint streams)."""

    def __init__(self, cfg: SkelWAMConfig):
        super().__init__()
        self.cfg = cfg
        self.video = VideoExpert(cfg)
        self.keypoint = KeypointExpert(cfg) if cfg.condition.has_keypoints else None
        self.gradient_checkpointing = False

    # ---- tokenisation ----------------------------------------------------------------------
    def video_tokens(self, latents: torch.Tensor, frame_t: torch.Tensor, stream: Stream) -> TokenSet:
        """A video stream (v^n or v^c): latents (B, C, F', H', W'), frame_t (B, F')."""
        role = VIDEO_NOISY_ROLE if stream is Stream.VIDEO_NOISY else VIDEO_COND_ROLE
        x = self.video.embed_latents(latents, role)
        emb, mod = self.video.embed_time(frame_t, x.dtype)
        pos = video_positions(*self.cfg.grid, device=x.device)
        cos, sin = rope_cos_sin(pos, self.cfg.video.head_dim, self.cfg.video.rope_theta, x.dtype)
        return TokenSet(x, emb, mod, cos, sin, _on(stream_meta(self.cfg, stream), x.device))

    def keypoint_tokens(self, keypoints: torch.Tensor, frame_t: torch.Tensor, stream: Stream) -> TokenSet:
        """A keypoint stream (k^h or k^n): keypoints (B, T, 2, 21, 4), frame_t (B, T)."""
        history = stream is Stream.KP_HISTORY
        x = self.keypoint.embed_keypoints(keypoints, KP_HISTORY_ROLE if history else KP_NOISY_ROLE)
        emb, mod = self.keypoint.embed_time(frame_t, x.dtype)
        n = keypoints.shape[1]
        frames = torch.arange(-n + 1, 1) if history else torch.arange(n)      # history ends at k_t
        pos = keypoint_positions(frames, self.cfg.clip.vae_temporal).to(x.device)
        cos, sin = rope_cos_sin(pos, self.cfg.video.head_dim, self.cfg.video.rope_theta, x.dtype)
        return TokenSet(x, emb, mod, cos, sin, _on(stream_meta(self.cfg, stream), x.device))

    # ---- the layer stack -------------------------------------------------------------------
    def run(self, video: TokenSet | None, keypoint: TokenSet | None, context: torch.Tensor | None,
            cache: KVCache | None = None, record_kv: bool = False):
        """Run all layers on live tokens, attending also to cached K/V.

        Returns (video hidden (B, Nv, Dv) or None, keypoint hidden (B, Nk, Dk) or None,
        KVCache of the live tokens or None).
        """
        parts = [(e, t) for e, t in ((self.video, video), (self.keypoint, keypoint)) if t is not None]
        query_meta = TokenMeta.cat([t.meta for _, t in parts])
        key_meta = query_meta if cache is None else TokenMeta.cat([cache.meta, query_meta])
        mask = stream_mask(query_meta, key_meta)
        xs = [t.x for _, t in parts]
        keys, values = [], []
        for i in range(self.cfg.video.num_layers):
            cached = None if cache is None else (cache.keys[i], cache.values[i])
            if self.gradient_checkpointing and torch.is_grad_enabled() and not record_kv:
                xs, kv = checkpoint(self._layer, i, parts, xs, context, mask, cached, use_reentrant=False)
            else:
                xs, kv = self._layer(i, parts, xs, context, mask, cached)
            keys.append(kv[0])
            values.append(kv[1])
        out = {id(e): x for (e, _), x in zip(parts, xs)}
        kv_cache = KVCache(tuple(keys), tuple(values), query_meta) if record_kv else None
        return out.get(id(self.video)), out.get(id(self.keypoint)), kv_cache

    def _layer(self, i, parts, xs, context, mask, cached):
        qs, ks, vs, mods = [], [], [], []
        for (expert, tokens), x in zip(parts, xs):
            block = expert.blocks[i]
            mod = block.modulate(tokens.t_mod)
            q, k, v = block.pre_attention(x, mod, tokens.cos, tokens.sin)
            qs.append(q), ks.append(k), vs.append(v), mods.append(mod)
        k_live, v_live = torch.cat(ks, dim=1), torch.cat(vs, dim=1)            # (B, N, h, hd)
        k_all = k_live if cached is None else torch.cat([cached[0], k_live], dim=1)
        v_all = v_live if cached is None else torch.cat([cached[1], v_live], dim=1)
        out = attention(torch.cat(qs, dim=1), k_all, v_all, mask)               # (B, N, h*hd)
        out = out.split([x.shape[1] for x in xs], dim=1)
        new_xs = [expert.blocks[i].post_attention(x, o, mod, context if expert is self.video else None)
                  for (expert, _), x, o, mod in zip(parts, xs, out, mods)]
        return new_xs, (k_live, v_live)

    # ---- heads -----------------------------------------------------------------------------
    def video_velocity(self, hidden: torch.Tensor, tokens: TokenSet) -> torch.Tensor:
        """v^n hidden (B, N, Dv) -> velocity (B, C, F', H', W')."""
        return self.video.unpatchify(self.video.head(hidden, tokens.t_emb))

    def keypoint_velocity(self, hidden: torch.Tensor, tokens: TokenSet) -> torch.Tensor:
        """k^n hidden (B, 2T, Dk) -> velocity (B, T, 2, 21, 4)."""
        return self.keypoint.unembed(self.keypoint.head(hidden, tokens.t_emb))

    # ---- full passes -----------------------------------------------------------------------
    def forward(self, inputs: MoTInputs, grouped: bool = False) -> MoTOutputs:
        """Training pass over the condition's streams: one joint pass, or the two groups G1, G2
        apart (without keypoint streams: v^n alone)."""
        if self.keypoint is None:
            vn_tokens = self.video_tokens(inputs.video_noisy, inputs.video_noisy_t, Stream.VIDEO_NOISY)
            vn, _, _ = self.run(vn_tokens, None, self.video.embed_text(inputs.text))
            return MoTOutputs(self.video_velocity(vn, vn_tokens), None)
        b = inputs.kp_history.shape[0]
        hist_t = torch.zeros(b, inputs.kp_history.shape[1], device=inputs.kp_history.device)
        tokens = {
            Stream.VIDEO_NOISY: self.video_tokens(inputs.video_noisy, inputs.video_noisy_t, Stream.VIDEO_NOISY),
            Stream.VIDEO_COND: self.video_tokens(inputs.video_cond, inputs.video_cond_t, Stream.VIDEO_COND),
            Stream.KP_HISTORY: self.keypoint_tokens(inputs.kp_history, hist_t, Stream.KP_HISTORY),
            Stream.KP_NOISY: self.keypoint_tokens(inputs.kp_noisy, inputs.kp_noisy_t, Stream.KP_NOISY),
        }
        context = self.video.embed_text(inputs.text)
        n_vn, n_kn = self.cfg.video_tokens, self.cfg.prediction_tokens
        if grouped:
            vn, _, _ = self.run(tokens[GROUP_1[0]], tokens[GROUP_1[1]], context)
            _, kn, _ = self.run(tokens[GROUP_2[0]], tokens[GROUP_2[1]], context)
        else:
            video = TokenSet.cat([tokens[Stream.VIDEO_NOISY], tokens[Stream.VIDEO_COND]])
            keypoint = TokenSet.cat([tokens[Stream.KP_HISTORY], tokens[Stream.KP_NOISY]])
            vx, kx, _ = self.run(video, keypoint, context)
            vn, kn = vx[:, :n_vn], kx[:, -n_kn:]
        return MoTOutputs(self.video_velocity(vn, tokens[Stream.VIDEO_NOISY]),
                          self.keypoint_velocity(kn, tokens[Stream.KP_NOISY]))


def _on(meta: TokenMeta, device) -> TokenMeta:
    return TokenMeta(meta.stream.to(device), meta.time.to(device))
