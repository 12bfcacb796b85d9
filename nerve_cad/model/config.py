"""The network's hyper-parameters and inference defaults, without torch.

What a model file records and what inference needs to know before any weight is read:
``NerveConfig``, the default occupancy thresholds and the test-time symmetries. Both the
training network (``network.NerveNet``, torch) and the inference network
(``infer.InferenceNet``, numpy) read them from here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["NerveConfig", "DEFAULT_THRESHOLD", "DEFAULT_LOW_THRESHOLD", "TTA_TRANSFORMS",
           "NOISE_LEVELS", "NOISY_FACE_LOGIT", "DETAIL_PROBABILITY", "PASS_PROBABILITY"]


@dataclass(frozen=True)
class NerveConfig:
    """Network hyper-parameters (the paper's defaults at 32^3).

    Attributes:
        resolution: r, cubes per axis.
        k: neighbours per point in the encoder (the point itself included).
        width: feature width W of every hidden layer.
        encoder_layers: linear layers of the point MLP.
        decoder_layers: linear layers of each decoder MLP.
        conv_layers: 3x3x3 convolutions on the cube features.
        candidate_dilation: decoded cubes are the cubes holding points dilated by this many
            cubes (when ``forward`` gets no ``candidates``).
        negative_slope: LeakyReLU slope.
        position_input: the encoder also reads each point's place in its cube (cube-local,
            in [-1, 1]^3, as the position decoder's output): a linear map of it is added to
            the point's feature after the max over its neighbours, before the last
            activation. The paper's encoder reads the neighbour offsets alone, which are the
            same wherever the cube boundaries fall, so which of two cubes an edge near their
            boundary lies in can only be guessed from the neighbouring cubes (our addition;
            False in the model files trained before it).
    """

    resolution: int = 32
    k: int = 8
    width: int = 128
    encoder_layers: int = 4
    decoder_layers: int = 5
    conv_layers: int = 3
    candidate_dilation: int = 1
    negative_slope: float = 0.01
    position_input: bool = False

    def __post_init__(self):
        for name in ("resolution", "k", "width", "encoder_layers", "decoder_layers"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"NerveConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.conv_layers < 0 or self.candidate_dilation < 0:
            raise ValueError("conv_layers and candidate_dilation must be >= 0")

    def to_dict(self) -> dict:
        return asdict(self)


#: Occupancy threshold of a model whose file records none.
DEFAULT_THRESHOLD = 0.5
#: Hysteresis: a cube above this probability is occupied too when occupied neighbours join
#: it to a cube above the threshold (``predict.hysteresis``). Chosen on the real val split
#: (benchmarks/thresholds.py; docs/benchmarks.md "Hysteresis thresholding").
DEFAULT_LOW_THRESHOLD = 0.4

#: Test-time augmentation averages positions and face logits over the passes on the cubes
#: whose identity-pass occupancy probability is at least this (below the low threshold,
#: so every cube that hysteresis may keep; the others keep the identity pass's).
DETAIL_PROBABILITY = 0.2
#: ... and decodes in the passes after the first only the cubes whose identity-pass
#: probability is at least this (and those that the faces read): the other cubes keep the
#: identity's probability, far below the low threshold.
PASS_PROBABILITY = 0.05

#: Test-time augmentation: exact symmetries of the grid, identity first, as (perm, signs):
#: new axis b takes old axis perm[b] times signs[b]. Pass i uses the first i.
TTA_TRANSFORMS: tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...] = (
    ((0, 1, 2), (1, 1, 1)),
    ((0, 1, 2), (-1, 1, 1)),
    ((1, 0, 2), (1, 1, -1)),
    ((2, 1, 0), (-1, -1, 1)),
)

#: A cloud's noise level (``predict.noise_level``: the 25th percentile over points of the
#: spread of a point's k network neighbours off their best plane, in half cubes of a 32^3
#: grid) at or under the first value is clean, at or over the second noisy. Measured on the
#: 64 real val parts' stress clouds (k = 8): 1-, 2- and 3-view simulated scans all under
#: 0.035; clean samples 63 of 64 under 0.05 (a revolved part of curved faces only reads
#: 0.155), 8192 points 60, 4096 points 57 (curved parts again, up to 0.30); Gaussian noise of
#: sigma l/4 63 of 64 over 0.1 (least 0.093), l/2 all (docs/benchmarks.md, "ninth session").
NOISE_LEVELS: tuple[float, float] = (0.05, 0.1)
#: The orientation logit above which a face flag is set on a noisy cloud (0 on a clean one,
#: linear in between): noise lowers the network's face confidence more than it moves the
#: links, and at -1 (probability 0.27) the curve recall at sigma l/4 rose 0.704 -> 0.813 and
#: the HD fell 0.211 -> 0.196 on the real val parts, while on clean clouds it traded
#: precision for recall with no gain in HD (docs/benchmarks.md, "ninth session").
NOISY_FACE_LOGIT = -1.0
