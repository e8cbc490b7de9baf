"""GPI-Net and its blocks (one module per block); weights I/O in weights.py."""

from .config import ModelConfig, model_config_for_profile
from .dmg import DMGBlock
from .embedding import GDFA, ContextualEmbedding, SCNonLocal
from .gfa import CrossAttention, GFABlock
from .gpinet import GPINet
from .layers import (ChannelAttention, ClassificationHead, PreActBlock, SpatialAttention,
                     channel_shuffle, spatial_consistency)
from .oi import OIBlock
from .weights import load_model_into, load_weights, read_weights, save_weights

__all__ = ['ModelConfig', 'model_config_for_profile', 'GPINet', 'ContextualEmbedding', 'GDFA',
           'SCNonLocal', 'OIBlock', 'GFABlock', 'CrossAttention', 'DMGBlock', 'PreActBlock',
           'ChannelAttention', 'SpatialAttention', 'ClassificationHead', 'channel_shuffle',
           'spatial_consistency', 'save_weights', 'load_weights', 'read_weights',
           'load_model_into']
