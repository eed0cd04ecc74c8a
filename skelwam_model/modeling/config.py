"""Frozen configuration dataclasses and the presets ``tiny``, ``small``, ``paper_real``, ``paper_sim``.

Stored fields are the free choices; every size that follows from them (tokens per frame, the
joint sequence length S, latent frame time stamps) is a property.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

from skelpipe.keypoints import CHANNELS
from skelpipe.skeleton import NUM_HANDS, NUM_KEYPOINTS

KEYPOINT_VALUES_PER_HAND = NUM_KEYPOINTS * len(CHANNELS)  # 84 = 21 joints x (u, v, d, m)
#: Degrees of freedom a velocity head's input loses to its (non-affine) LayerNorm: the mean and
#: the scale. A head of width D can therefore reach at most D - 2 output directions at a given flow
#: time, so a stream needs D >= values + 2 for its velocity to span every output direction.
HEAD_NORM_DOF = 2


#: torch intra-op threads per process for training and evaluation. On the 2-core CI machine one
#: thread is fastest (a tiny step: 0.037 s with one thread, 0.33 s with torch's default of two;
#: docs/benchmarks.md, train_step)
class LossWeighting(enum.Enum):
    """omega(tau) of one flow."""

    BUMP = "bump"        # Fast-WAM / Wan: exp(-2 ((t - 500) / 1000)^2), shifted to 0 at both ends, mean 1
    UNIFORM = "uniform"  # 1 at every tau, so the sampler's first step (tau = 1) is trained as much as any


DEFAULT_THREADS = 1


class VideoTimeAnchor(enum.Enum):
    """Which frame of a latent's 4-frame window stamps its control time in the Action Expert."""

    LAST = "last"    # latent l -> frame 4l (no future leak; the default)
    FIRST = "first"  # latent l -> frame max(0, 4l-3) (leaks up to 3 future frames; ablation)


class Condition(enum.Enum):
    """What the model sees and predicts: the paper's ablations as a run setting.

    skeleton: overlay video + keypoint streams (the method); keypoints: raw RGB video + keypoint
    streams ("w/o overlay"); overlay: overlay video, no keypoint streams ("w/o keypoints");
    rgb: raw RGB video, no keypoint streams ("w/o both")."""

    SKELETON = "skeleton"
    KEYPOINTS = "keypoints"
    OVERLAY = "overlay"
    RGB = "rgb"

    @property
    def video_feature(self) -> str:
        """The dataset video the Video Expert is trained on and predicts."""
        from skelpipe.dataset.schema import OVERLAY_FEATURE, RGB_FEATURE
        return OVERLAY_FEATURE if self in (Condition.SKELETON, Condition.OVERLAY) else RGB_FEATURE

    @property
    def has_keypoints(self) -> bool:
        """Whether the keypoint streams (history k^h, prediction k^n) exist."""
        return self in (Condition.SKELETON, Condition.KEYPOINTS)


@dataclass(frozen=True)
class ClipConfig:
    """One training clip: keypoint frames, history, stride and the image / VAE geometry."""

    num_frames: int = 13          # keypoint (and video) frames per clip, anchor included
    history: int = 3              # keypoint-history frames H, ending at the anchor k_t
    stride: int = 6               # control steps between two clip frames (6 real, 3 sim)
    control_hz: float = 30.0      # the control rate strides count in (real: 30 Hz)
    image_size: tuple[int, int] = (384, 384)  # (height, width) pixels of the overlay frames
    vae_temporal: int = 4         # VAE temporal compression (causal first frame)
    vae_spatial: int = 16         # VAE spatial compression

    @property
    def latent_frames(self) -> int:
        """T' = 1 + (T - 1) / 4."""
        return 1 + (self.num_frames - 1) // self.vae_temporal

    @property
    def latent_size(self) -> tuple[int, int]:
        """(H', W') latent grid."""
        return (self.image_size[0] // self.vae_spatial, self.image_size[1] // self.vae_spatial)

    @property
    def action_len(self) -> int:
        """Action steps per chunk: s * (T - 1) + 1 (73 real, 37 sim)."""
        return self.stride * (self.num_frames - 1) + 1

    @property
    def stride_s(self) -> float:
        """Seconds between two clip frames (0.2 s real)."""
        return self.stride / self.control_hz

    @property
    def horizon_s(self) -> float:
        """Seconds from the anchor to the last clip frame / action step (2.4 s real)."""
        return self.stride * (self.num_frames - 1) / self.control_hz


@dataclass(frozen=True)
class VideoExpertConfig:
    """Wan2.2 DiT (the Video Expert); names and defaults follow Wan2.2-TI2V-5B."""

    latent_channels: int = 48
    patch: tuple[int, int, int] = (1, 2, 2)
    dim: int = 3072
    ffn_dim: int = 14336
    num_heads: int = 24
    head_dim: int = 128
    num_layers: int = 30
    text_dim: int = 4096
    text_len: int = 128
    freq_dim: int = 256
    eps: float = 1e-6
    rope_theta: float = 10000.0
    role_embedding: bool = True   # distinct (zero-init) role embeddings for v^n / v^c

    @property
    def attn_dim(self) -> int:
        return self.num_heads * self.head_dim


@dataclass(frozen=True)
class KeypointExpertConfig:
    """Keypoint Expert: Wan blocks at its own width, heads shared with the Video Expert, no text."""

    dim: int = 1024
    ffn_dim: int = 4096
    zero_init_head: bool = True   # initial keypoint velocity is 0 (adaLN-Zero style)


@dataclass(frozen=True)
class ActionExpertConfig:
    """The causal Action Expert (robot only)."""

    dim: int = 1024
    ffn_dim: int = 4096
    num_blocks: int = 2
    num_heads: int = 16
    action_dim: int = 42
    freq_dim: int = 256
    eps: float = 1e-6
    video_time_anchor: VideoTimeAnchor = VideoTimeAnchor.LAST
    keypoint_lookahead: int = 0   # keypoint frames an action step may see past its own time (0: the paper's mask)

    @property
    def head_dim(self) -> int:
        return self.dim // self.num_heads


@dataclass(frozen=True)
class FlowConfig:
    """Flow matching: time shifts, sampler steps, condition-noise augmentation, loss weights."""

    shift_video: float = 5.0
    shift_keypoint: float = 1.0
    shift_action: float = 1.0
    steps_video: int = 3
    steps_keypoint: int = 3
    steps_action: int = 5
    num_train_timesteps: int = 1000   # the model is fed t = 1000 * tau (continuous)
    cond_noise_prob: float = 0.5      # P(video-condition latents get noise)
    cond_noise_max: float = 0.2       # sigma_c ~ U(0, max) when noised
    weight_video: float = 1.0
    weight_keypoint: float = 2.0
    weight_action: float = 2.0
    action_video_from_condition: bool = True  # V_t for L_a: the noise-augmented v^c latents
    weighting_video: LossWeighting = LossWeighting.BUMP      # omega(tau) per flow (flow.LossWeighting)
    weighting_keypoint: LossWeighting = LossWeighting.BUMP
    weighting_action: LossWeighting = LossWeighting.BUMP

    def __post_init__(self) -> None:
        for key in ("weighting_video", "weighting_keypoint", "weighting_action"):
            object.__setattr__(self, key, LossWeighting(getattr(self, key)))


@dataclass(frozen=True)
class SkelWAMConfig:
    """The whole model: clip geometry, three experts, flow matching, and which streams exist
    (``condition``: the paper's ablations; without keypoints there is no Keypoint Expert, no
    k^h / k^n / v^c streams and no keypoint input to the Action Expert)."""

    clip: ClipConfig = field(default_factory=ClipConfig)
    video: VideoExpertConfig = field(default_factory=VideoExpertConfig)
    keypoint: KeypointExpertConfig = field(default_factory=KeypointExpertConfig)
    action: ActionExpertConfig = field(default_factory=ActionExpertConfig)
    flow: FlowConfig = field(default_factory=FlowConfig)
    condition: Condition = Condition.SKELETON

    def __post_init__(self) -> None:
        object.__setattr__(self, "condition", Condition(self.condition))
        c, v = self.clip, self.video
        if (c.num_frames - 1) % c.vae_temporal:
            raise ValueError(f"clip.num_frames - 1 must be a multiple of {c.vae_temporal}")
        if any(s % c.vae_spatial for s in c.image_size):
            raise ValueError(f"clip.image_size must be multiples of {c.vae_spatial}")
        h, w = c.latent_size
        if v.patch[0] != 1 or h % v.patch[1] or w % v.patch[2]:
            raise ValueError("video.patch must be (1, p, q) dividing the latent grid")
        if v.head_dim % 2 or v.head_dim < 6:
            raise ValueError("video.head_dim must be even and >= 6 (3-D RoPE split)")
        if self.action.dim % self.action.num_heads:
            raise ValueError("action.dim must be a multiple of action.num_heads")
        if not 0 <= self.action.keypoint_lookahead < c.num_frames:
            raise ValueError(f"action.keypoint_lookahead must be 0..{c.num_frames - 1} frames, "
                             f"got {self.action.keypoint_lookahead}")
        for stream, width, values in self.head_widths():
            if width < values + HEAD_NORM_DOF:
                raise ValueError(f"{stream} is {width} wide but its velocity head predicts {values} values per "
                                 f"token; the width must be >= {values + HEAD_NORM_DOF} (values + "
                                 f"{HEAD_NORM_DOF} for the head's LayerNorm), or the head cannot represent "
                                 "every velocity and the sampler's noise survives in the missing directions")

    def head_widths(self) -> tuple[tuple[str, int, int], ...]:
        """(stream, token width, values its velocity head predicts per token) of every stream
        that exists under ``condition``: the Video Expert's patch, the keypoint hand token, the
        action step."""
        v = self.video
        out = [("video.dim", v.dim, v.latent_channels * math.prod(v.patch)),
               ("action.dim", self.action.dim, self.action.action_dim)]
        if self.condition.has_keypoints:
            out.insert(1, ("keypoint.dim", self.keypoint.dim, KEYPOINT_VALUES_PER_HAND))
        return tuple(out)

    # ---- derived sizes -------------------------------------------------------------------
    @property
    def grid(self) -> tuple[int, int, int]:
        """(F', H'/p, W'/q): latent frames and the patch grid."""
        h, w = self.clip.latent_size
        return (self.clip.latent_frames, h // self.video.patch[1], w // self.video.patch[2])

    @property
    def tokens_per_latent_frame(self) -> int:
        return self.grid[1] * self.grid[2]

    @property
    def video_tokens(self) -> int:
        """Tokens of one video stream (v^n or v^c)."""
        return self.grid[0] * self.tokens_per_latent_frame

    @property
    def history_tokens(self) -> int:
        return NUM_HANDS * self.clip.history

    @property
    def prediction_tokens(self) -> int:
        return NUM_HANDS * self.clip.num_frames

    @property
    def seq_len(self) -> int:
        """Joint MoT sequence S = 2 * video + 2H + 2T (1184 real, 1186 sim); without keypoint
        streams only v^n remains (S = video tokens)."""
        if not self.condition.has_keypoints:
            return self.video_tokens
        return 2 * self.video_tokens + self.history_tokens + self.prediction_tokens

    @property
    def latent_shape(self) -> tuple[int, int, int, int]:
        """(C, F', H', W') of one clip's VAE latents."""
        return (self.video.latent_channels, self.clip.latent_frames, *self.clip.latent_size)

    @property
    def keypoint_shape(self) -> tuple[int, int, int]:
        return (NUM_HANDS, NUM_KEYPOINTS, len(CHANNELS))

    @property
    def latent_frame_times(self) -> tuple[int, ...]:
        """Control-step time stamp of each latent frame (Action Expert video mask)."""
        s, r = self.clip.stride, self.clip.vae_temporal
        if self.action.video_time_anchor is VideoTimeAnchor.LAST:
            return tuple(s * r * l for l in range(self.clip.latent_frames))
        return tuple(s * max(0, r * l - (r - 1)) for l in range(self.clip.latent_frames))

    def with_(self, **parts) -> SkelWAMConfig:
        """A copy with some parts replaced, e.g. ``cfg.with_(video=replace(cfg.video, num_layers=2))``."""
        return replace(self, **parts)
