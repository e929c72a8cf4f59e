"""What a reconstructor is built and trained with, and the named presets of `train recon`.

`ReconModelConfig` fixes the architecture and the input (crop size and margin), so inference
reads it from the checkpoint and crops user images exactly as training cropped renders.
`ReconTrainConfig` holds everything else that changes what a run learns. Both are stored as
JSON in every checkpoint; their option fields are `train recon`'s flags.

Two reconstructors (`--model`): "layers", the layered-depth U-Net (`LayeredModelConfig`,
`LayeredTrainConfig`), and "pifu", the pixel-aligned implicit function (`ReconModelConfig`,
`ReconTrainConfig`). The model config's `model` field names which one a checkpoint holds.

PIFu presets:
- "paper": PIFu's sizes (512 x 512 input, 4 stacked hourglasses of depth 2 and width 256, the
  MLP 257-1024-512-256-128-1 with skips, PIFu's ConvBlocks, 5,000 query points per view) and
  Tex-PIFu's texture branch (its own image filter, RGB at 5,000 jittered surface points), for
  a GPU.
- "cpu": 256 x 256 input, one hourglass of width 64, a 128-64-32 MLP, 1,024 query points and
  512 texture points per view, batch 4, 40 epochs: about 1.1 s of one core per step, so a few
  hundred views train in about an hour on 1-2 CPU cores.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from pipelines.reconstruction.crop import DEFAULT_MARGIN
from schemas.options import JsonConfig, option

VIEW_FILTERS = ("orthographic", "all")
MODELS = ("layers", "pifu")
NORMS = ("group", "batch")


@dataclass(frozen=True)
class ReconModelConfig(JsonConfig):
    """Architecture and input of the reconstructor.

    Attributes
    ----------
    image_size, crop_margin
        Side of the square network input, and the share of the mask's longer side added
        around it when cropping (`pipelines.reconstruction.crop`).
    stem_channels, channels, stacks, depth, feature_dim
        Image filter: a 7x7 stride-2 stem, a pooling stage (features at 1/4 resolution),
        `stacks` hourglasses of `depth` levels and `channels` width, each ending in a
        `feature_dim` map (intermediate supervision on every stack).
    mlp_widths
        Hidden widths of the occupancy MLP on [feature, z] (input skips into every layer).
    texture_channels, texture_stacks, texture_feature_dim, texture_mlp_widths
        Tex-PIFu's branch: its own filter and an MLP on [texture feature, frozen shape
        feature, z] to RGB.
    """

    image_size: int = field(default=512, metadata=option("network input side in pixels"))
    crop_margin: float = field(default=DEFAULT_MARGIN, metadata=option(
        "share of the mask's longer side added around it when cropping"))
    stem_channels: int = 64
    channels: int = field(default=256, metadata=option("hourglass width"))
    stacks: int = field(default=4, metadata=option("stacked hourglasses"))
    depth: int = field(default=2, metadata=option("levels per hourglass"))
    feature_dim: int = field(default=256, metadata=option("pixel-aligned feature size"))
    mlp_widths: tuple[int, ...] = field(default=(1024, 512, 256, 128),
                                        metadata=option("occupancy MLP hidden widths"))
    texture_channels: int = 256
    texture_stacks: int = 1
    texture_feature_dim: int = 256
    texture_mlp_widths: tuple[int, ...] = (1024, 512, 256, 128)
    model: str = "pifu"

    def __post_init__(self) -> None:
        if self.model != "pifu":
            raise ValueError(f"a PIFu model config names model 'pifu', not {self.model!r}")
        if self.image_size < 16 or self.image_size % 4:
            raise ValueError("image_size must be a multiple of 4 and at least 16")
        if self.image_size // 4 < 2 ** self.depth:
            raise ValueError(f"an hourglass of depth {self.depth} needs image_size >= "
                             f"{4 * 2 ** self.depth}")
        if min(self.stacks, self.depth, self.texture_stacks) < 1:
            raise ValueError("stacks, depth and texture_stacks must be at least 1")
        if not 0.0 <= self.crop_margin <= 2.0:
            raise ValueError("crop_margin must lie in [0, 2]")


@dataclass(frozen=True)
class _ViewRun(JsonConfig):
    """What both reconstructors' runs share: which views they train on, how crops are
    jittered, the shuffle buffer, the seed and the starting weights (see `ReconTrainConfig`'s
    attributes)."""

    crop_jitter: float = field(default=0.05, metadata=option(
        "random scale and shift of training crops, share of the box side"))
    views: str = field(default="orthographic", metadata=option(
        "views to train on", choices=VIEW_FILTERS))
    max_elevation: float = field(default=90.0, metadata=option(
        "train on cameras within this many degrees of the horizon only"))
    shuffle_buffer: int = field(default=64, metadata=option("views in the shuffle buffer"))
    seed: int = field(default=0, metadata=option("seed of initialization and data draws"))
    init: str = field(default="", metadata=option(
        "start from this reconstructor checkpoint's weights (fine-tuning; same model config)"))

    def __post_init__(self) -> None:
        if not 0.0 <= self.crop_jitter < 0.5:
            raise ValueError("crop_jitter must lie in [0, 0.5)")
        if self.views not in VIEW_FILTERS:
            raise ValueError(f"views must be one of {VIEW_FILTERS}, not {self.views!r}")


@dataclass(frozen=True)
class ReconTrainConfig(_ViewRun):
    """Everything besides the architecture that changes what a `train recon` run learns.

    Attributes
    ----------
    epochs, batch_size, lr, weight_decay, grad_clip
        Passes over the train views, views per batch, Adam's settings, max gradient norm
        (0: off); the learning rate decays polynomially (power 0.9) over the run.
    query_points, surface_points
        Per view and step: labelled query points drawn from the mesh's stored samples (the
        occupancy loss) and coloured surface points (the texture loss).
    surface_jitter
        Standard deviation of the Gaussian offset of the texture points, in bounding radii
        (Tex-PIFu defines colour near the surface, not only on it).
    crop_jitter
        Training views' crop boxes are scaled by up to this share and shifted by up to this
        share of their side (PIFu's scale and translation augmentation); validation and
        inference use the exact crop.
    lambda_texture
        Weight of the texture L1 term; the texture branch sees the shape features detached,
        so the term never changes the shape network (Tex-PIFu's frozen encoder).
    views
        "orthographic": train on the orthographic views only (the inference camera); "all".
    max_elevation
        Train and validate on cameras within this many degrees of the horizon only (the views
        a photograph taken at about the object's height gives).
    shuffle_buffer
        Views in the streaming shuffle buffer.
    seed
        Seeds initialization and the data order and draws.
    init
        A reconstructor checkpoint (same model config) whose weights the run starts from
        instead of random ones, with a fresh optimizer and schedule: fine-tuning on new data
        or samples; "" for none.
    """

    epochs: int = field(default=100, metadata=option("passes over the train views"))
    batch_size: int = field(default=4, metadata=option("views per batch"))
    lr: float = field(default=1e-3, metadata=option("Adam's initial learning rate"))
    weight_decay: float = field(default=0.0, metadata=option("Adam's L2 penalty"))
    grad_clip: float = field(default=0.0, metadata=option("max gradient norm (0: off)"))
    query_points: int = field(default=5000, metadata=option("occupancy points per view"))
    surface_points: int = field(default=5000, metadata=option("texture points per view"))
    surface_jitter: float = field(default=0.01, metadata=option(
        "texture point offset sigma in bounding radii"))
    lambda_texture: float = field(default=1.0, metadata=option("weight of the texture L1"))

    def __post_init__(self) -> None:
        if min(self.epochs, self.batch_size, self.query_points, self.surface_points) < 1:
            raise ValueError("epochs, batch_size and the point counts must be at least 1")
        super().__post_init__()


@dataclass(frozen=True)
class LayeredModelConfig(JsonConfig):
    """Architecture and input of the layered-depth reconstructor.

    Attributes
    ----------
    image_size, crop_margin
        Side of the square network input and the crop margin (as PIFu's).
    output_size
        Side of the predicted layer maps; image_size must be a multiple of it.
    layers
        K, the peeled depth layers predicted per pixel (entry, exit, entry, exit, ...).
    widths
        U-Net widths from the output resolution down; each further level halves it.
    norm
        "group" (group norm) or "batch" (batch norm) after every convolution.
    """

    image_size: int = field(default=256, metadata=option("network input side in pixels"))
    crop_margin: float = field(default=DEFAULT_MARGIN, metadata=option(
        "share of the mask's longer side added around it when cropping"))
    output_size: int = field(default=128, metadata=option("side of the predicted layer maps"))
    layers: int = field(default=4, metadata=option("depth layers per pixel"))
    widths: tuple[int, ...] = field(default=(16, 32, 48, 64, 96), metadata=option(
        "U-Net widths from the output resolution down"))
    norm: str = field(default="group", metadata=option(
        "normalization after every convolution", choices=NORMS))
    model: str = "layers"

    def __post_init__(self) -> None:
        if self.model != "layers":
            raise ValueError(f"a layered model config names model 'layers', not {self.model!r}")
        if self.image_size % self.output_size or self.output_size < 8:
            raise ValueError("image_size must be a multiple of output_size (at least 8)")
        if self.output_size % 2 ** (len(self.widths) - 1):
            raise ValueError(f"output_size {self.output_size} cannot be halved "
                             f"{len(self.widths) - 1} times")
        if self.norm not in NORMS:
            raise ValueError(f"norm must be one of {NORMS}, not {self.norm!r}")
        if self.layers < 2 or self.layers % 2:
            raise ValueError("layers must be an even number (entry and exit pairs), at least 2")
        if not 0.0 <= self.crop_margin <= 2.0:
            raise ValueError("crop_margin must lie in [0, 2]")


@dataclass(frozen=True)
class LayeredTrainConfig(_ViewRun):
    """What a layered-reconstructor run learns with.

    Attributes
    ----------
    epochs, batch_size, lr, weight_decay, grad_clip, crop_jitter, views, max_elevation,
    shuffle_buffer, seed, init
        As `ReconTrainConfig`'s.
    occluded_weight
        Weight of the depth L1 on layers 2..K relative to layer 1 (PeeledHuman weights hidden
        layers up: they are the ones a silhouette does not explain).
    lambda_hit, lambda_gradient, lambda_chamfer, lambda_albedo, lambda_relief
        Weights of the hit BCE, the L1 on depth gradients, the Chamfer distance between
        back-projected predicted and true layer points, the albedo L1, and the depth L1 less
        each view's best-fitting plane.
    chamfer_points
        Points per view drawn for the Chamfer term.
    """

    epochs: int = field(default=30, metadata=option("passes over the train views"))
    batch_size: int = field(default=8, metadata=option("views per batch"))
    lr: float = field(default=2e-3, metadata=option("Adam's initial learning rate"))
    weight_decay: float = field(default=0.0, metadata=option("Adam's L2 penalty"))
    grad_clip: float = field(default=1.0, metadata=option("max gradient norm (0: off)"))
    occluded_weight: float = field(default=3.0, metadata=option(
        "depth L1 weight of layers 2..K relative to layer 1"))
    lambda_hit: float = field(default=1.0, metadata=option("weight of the hit BCE"))
    lambda_gradient: float = field(default=1.0, metadata=option(
        "weight of the depth-gradient L1"))
    lambda_chamfer: float = field(default=1.0, metadata=option("weight of the Chamfer term"))
    lambda_albedo: float = field(default=0.5, metadata=option("weight of the albedo L1"))
    lambda_relief: float = field(default=0.0, metadata=option(
        "weight of the depth L1 less each view's best plane (blind to its tilt and offset)"))
    chamfer_points: int = field(default=1024, metadata=option(
        "points per view in the Chamfer term"))

    def __post_init__(self) -> None:
        if min(self.epochs, self.batch_size, self.chamfer_points) < 1:
            raise ValueError("epochs, batch_size and chamfer_points must be at least 1")
        super().__post_init__()


LAYERED_PRESETS: dict[str, tuple[LayeredModelConfig, LayeredTrainConfig]] = {
    "cpu": (LayeredModelConfig(), LayeredTrainConfig()),
}

CPU_MODEL = ReconModelConfig(image_size=256, stem_channels=32, channels=64, stacks=1, depth=2,
                             feature_dim=64, mlp_widths=(128, 64, 32), texture_channels=32,
                             texture_feature_dim=32, texture_mlp_widths=(64, 32))
RECON_PRESETS: dict[str, tuple[ReconModelConfig, ReconTrainConfig]] = {
    "paper": (ReconModelConfig(), ReconTrainConfig()),
    "cpu": (CPU_MODEL, replace(ReconTrainConfig(), epochs=40, batch_size=4, lr=1e-3,
                               query_points=1024, surface_points=512)),
}

