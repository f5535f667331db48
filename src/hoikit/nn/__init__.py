"""Reusable network blocks: conv blocks, MLPs, convolutional pose machines, encoder-decoder
generators, PatchGAN discriminators, keypoint heatmaps, positional encodings."""

from .conv import NORMS, ConvBlock, ConvEncoder, ResidualBlock, norm_layer
from .cpm import ConvolutionalPoseMachine, CPMOutput
from .discriminator import PatchDiscriminator
from .encdec import EncoderDecoder
from .encoding import PositionalEncoding, encoding_dim, positional_encoding
from .heatmaps import HeatmapPeaks, gaussian_heatmaps, heatmap_argmax, heatmap_to_image, image_to_heatmap
from .mlp import MLP

__all__ = [
    "NORMS", "norm_layer", "ConvBlock", "ResidualBlock", "ConvEncoder",
    "MLP",
    "ConvolutionalPoseMachine", "CPMOutput",
    "EncoderDecoder",
    "PatchDiscriminator",
    "HeatmapPeaks", "gaussian_heatmaps", "heatmap_argmax", "heatmap_to_image", "image_to_heatmap",
    "PositionalEncoding", "encoding_dim", "positional_encoding",
]
