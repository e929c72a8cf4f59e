"""The carving classifier's model and training settings (stored as JSON in its checkpoints;
their option fields are `train carving`'s flags), and its presets."""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas.options import JsonConfig, option


@dataclass(frozen=True)
class CarvingModelConfig(JsonConfig):
    """The MLP from a tet's features to its inside logit.

    Attributes
    ----------
    hidden, layers
        Width and count of the hidden layers.
    threshold
        Inside probability above which a tet is kept at inference.
    """

    hidden: int = field(default=128, metadata=option("hidden layer width"))
    layers: int = field(default=3, metadata=option("hidden layers"))
    threshold: float = field(default=0.5, metadata=option(
        "inside probability above which inference keeps a tet"))

    def __post_init__(self) -> None:
        if min(self.hidden, self.layers) < 1:
            raise ValueError("hidden and layers must be at least 1")
        if not 0 < self.threshold < 1:
            raise ValueError(f"threshold must lie in (0, 1), got {self.threshold}")


@dataclass(frozen=True)
class CarvingTrainConfig(JsonConfig):
    """What a carving run learns with: binary cross-entropy on the tets of every train row,
    AdamW under a one-cycle schedule, the batch order from `seed`.

    Attributes
    ----------
    epochs, batch_size, lr, weight_decay, seed
        The schedule's passes over the train tets, tets per step, peak learning rate, AdamW's
        decay, and the seed of the initial weights and the batch order.
    """

    epochs: int = field(default=4, metadata=option("passes over the train tets"))
    batch_size: int = field(default=8192, metadata=option("tets per step"))
    lr: float = field(default=2e-3, metadata=option("peak learning rate (one-cycle)"))
    weight_decay: float = field(default=1e-4, metadata=option("AdamW's decay"))
    seed: int = field(default=0, metadata=option("seed of the weights and batch order"))

    def __post_init__(self) -> None:
        if min(self.epochs, self.batch_size) < 1:
            raise ValueError("epochs and batch_size must be at least 1")


# name: (model config, training config)
CARVING_PRESETS: dict[str, tuple[CarvingModelConfig, CarvingTrainConfig]] = {
    "default": (CarvingModelConfig(), CarvingTrainConfig()),
    "tiny": (CarvingModelConfig(hidden=16, layers=1),
             CarvingTrainConfig(epochs=1, batch_size=1024)),
}
