"""PG-Net contextual embedding: GDFA + shared CA/SA + spatially-consistent non-local layers."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from .layers import (IN_EPS, ChannelAttention, Conv1x1, PreActBlock, SpatialAttention,
                     attention, channel_shuffle, instance_batch_norm)
from .sparse import SparseCompatibility


class GDFA(nn.Module):
    """Grouped dense fusion: (B, C, N) -> (B, C, N).

    Groups x_0..x_{G-1}; s_k = g_k(s_{k-1} + x_0 + ... + x_k) (s_0 term absent for k = 0);
    out = shuffle(cat(s) + f).
    """

    def __init__(self, channels: int, groups: int = 4) -> None:
        super().__init__()
        self.groups = groups
        width = channels // groups
        self.blocks = nn.ModuleList(PreActBlock(width, width) for _ in range(groups))

    def forward(self, f: Tensor) -> Tensor:
        xs = f.chunk(self.groups, dim=1)
        outs, prefix, s = [], None, None
        for x, block in zip(xs, self.blocks):
            prefix = x if prefix is None else prefix + x       # x_0 + ... + x_k
            s = block(prefix if s is None else s + prefix)
            outs.append(s)
        return channel_shuffle(torch.cat(outs, dim=1) + f, self.groups)


class SCNonLocal(nn.Module):
    """Non-local attention modulated by spatial consistency: (B, C, N), (B, N, N) -> (B, C, N).

    A = softmax_j(M_sc[i, j] * Q_i . K_j / sqrt(C)); msg = MLP(sum_j A[i, j] V_j), gated by
    this layer's own channel and spatial attention; returns f + msg.
    """

    def __init__(self, channels: int, reduction: int = 16) -> None:
        super().__init__()
        half = channels // 2
        self.q, self.k, self.v = (PreActBlock(channels, channels) for _ in range(3))
        self.mlp = nn.Sequential(
            Conv1x1(channels, half), nn.InstanceNorm1d(half, eps=IN_EPS),
            nn.BatchNorm1d(half), nn.ReLU(),
            Conv1x1(half, half), nn.InstanceNorm1d(half, eps=IN_EPS),
            nn.BatchNorm1d(half), nn.ReLU(),
            Conv1x1(half, channels))
        self.ca = ChannelAttention(channels, reduction)
        self.sa = SpatialAttention()
        self.scale = 1.0 / math.sqrt(channels)

    def forward(self, f: Tensor, m_sc: Tensor | SparseCompatibility) -> Tensor:
        q, k, v = self.q(f) * self.scale, self.k(f), self.v(f)        # (B, C, N)
        msg = self._mlp(attention(q, k, v, m_sc))                      # (B, C, N)
        msg = self.ca(msg) * msg
        msg = self.sa(msg) * msg
        return f + msg

    def _mlp(self, x: Tensor) -> Tensor:
        """self.mlp, with each IN -> BN pair fused in eval mode (instance_batch_norm)."""
        conv1, in1, bn1, _, conv2, in2, bn2, _, conv3 = self.mlp
        x = torch.relu(instance_batch_norm(conv1(x), in1, bn1))
        x = torch.relu(instance_batch_norm(conv2(x), in2, bn2))
        return conv3(x)


class ContextualEmbedding(nn.Module):
    """Conv 6 -> C, then L layers of GDFA, shared CA/SA and SCNonLocal: (B, 6, N) -> (B, C, N)."""

    def __init__(self, channels: int = 128, num_layers: int = 12, groups: int = 4,
                 reduction: int = 16, in_channels: int = 6) -> None:
        super().__init__()
        self.stem = Conv1x1(in_channels, channels)
        self.gdfa = nn.ModuleList(GDFA(channels, groups) for _ in range(num_layers))
        self.nonlocal_layers = nn.ModuleList(
            SCNonLocal(channels, reduction) for _ in range(num_layers))
        self.ca = ChannelAttention(channels, reduction)   # one pair shared by all layers
        self.sa = SpatialAttention()

    def forward(self, x: Tensor, m_sc: Tensor | SparseCompatibility) -> Tensor:
        f = self.stem(x)
        for gdfa, nonlocal_layer in zip(self.gdfa, self.nonlocal_layers):
            m = gdfa(f)
            m = self.ca(m) * m
            m = self.sa(m) * m
            f = nonlocal_layer(f + m, m_sc)
        return f
