"""Reusable network blocks: conv blocks, MLPs, convolutional pose machines, encoder-decoder
generators, PatchGAN discriminators, keypoint heatmaps, positional encodings, stacked hourglasses,
graph convolutions and attention (CBAM spatial, dense mutual attention)."""

from .attention import MutualAttention, MutualAttentionOutput, SpatialAttention, scaled_dot_attention
from .conv import NORMS, ConvBlock, ConvEncoder, ResidualBlock, norm_layer
from .cpm import ConvolutionalPoseMachine, CPMOutput
from .discriminator import PatchDiscriminator
from .encdec import EncoderDecoder
from .encoding import PositionalEncoding, encoding_dim, positional_encoding
from .graph import GraphConv, GraphResBlock, graph_propagate
from .heatmaps import HeatmapPeaks, gaussian_heatmaps, heatmap_argmax, heatmap_to_image, image_to_heatmap
from .hourglass import BottleneckResidual, Hourglass, HourglassOutput, StackedHourglass
from .mlp import MLP
from .reductions import masked_mean

__all__ = [
    "NORMS", "norm_layer", "ConvBlock", "ResidualBlock", "ConvEncoder",
    "MLP", "masked_mean",
    "ConvolutionalPoseMachine", "CPMOutput",
    "EncoderDecoder",
    "PatchDiscriminator",
    "HeatmapPeaks", "gaussian_heatmaps", "heatmap_argmax", "heatmap_to_image", "image_to_heatmap",
    "PositionalEncoding", "encoding_dim", "positional_encoding",
    "BottleneckResidual", "Hourglass", "StackedHourglass", "HourglassOutput",
    "GraphConv", "GraphResBlock", "graph_propagate",
    "SpatialAttention", "MutualAttention", "MutualAttentionOutput", "scaled_dot_attention",
]
