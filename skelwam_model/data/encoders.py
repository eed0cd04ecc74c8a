"""The frozen encoders' settings (light: no torch), one config shared by ``encode`` and ``train``."""

from __future__ import annotations

from pathlib import Path

from pydantic import field_validator

from skelpipe.config import StageConfig, one_of, option

#: storage dtypes of cached latents (torch dtypes of the same names)
LATENT_DTYPES = ("float32", "bfloat16", "float16")


class EncoderSpec(StageConfig):
    """The frozen encoders. vae: "tiny" (the built-in conv VAE, weights seeded by ``vae_seed``), a
    ``skelpipe train-vae`` folder (the trained tiny VAE) or a local Wan2.2 VAE folder;
    text_embeddings: a precomputed umT5 safetensors file, or None for the deterministic hash
    encoder; latent_dtype: storage dtype of cached latents."""

    vae: str = option("tiny", "'tiny' (seeded), a `skelpipe train-vae` folder or a local Wan2.2 VAE folder; the run "
                              "stores its path and weights hash.")
    vae_seed: int = option(0, "Seed of the built-in tiny VAE's weights.", cli=False)
    text_embeddings: Path | None = option(None, "Precomputed umT5 embeddings (.safetensors).")
    latent_dtype: str = option("float32", "Storage dtype of cached latents: float32, bfloat16, float16 (as in "
                                          "`encode`).")

    @field_validator("latent_dtype")
    @classmethod
    def _dtype(cls, value: str) -> str:
        return one_of(value, LATENT_DTYPES)

    def to_json(self) -> dict:
        return {"vae": self.vae, "vae_seed": self.vae_seed, "latent_dtype": self.latent_dtype,
                "text_embeddings": None if self.text_embeddings is None else str(self.text_embeddings)}

    @staticmethod
    def from_json(obj: dict) -> EncoderSpec:
        te = obj.get("text_embeddings")
        return EncoderSpec(obj["vae"], int(obj.get("vae_seed", 0)), None if te is None else Path(te),
                           obj.get("latent_dtype", "float32"))


__all__ = ["EncoderSpec", "LATENT_DTYPES"]
