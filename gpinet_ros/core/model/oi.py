"""OI, orthogonal integration (paper section 3.3; commented out in the released code)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .layers import Conv1x1


class OIBlock(nn.Module):
    """Weighted global context, orthogonal split and fusion: (B, C, N) -> (B, C, N).

    w = L1-normalise_N(tanh(relu(conv(f)))): the paper maps F to inlier weights "by
    convolution", so the block owns that 1x1 conv. g = L2-normalise_C(bottleneck(sum_N w f));
    orth = f - (f . g) g; out = f + fuse(cat(orth, g)).
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        quarter = max(channels // 4, 1)
        self.weight_conv = Conv1x1(channels, 1)
        self.bottleneck = nn.Sequential(Conv1x1(channels, quarter), nn.BatchNorm1d(quarter),
                                        nn.ReLU(), Conv1x1(quarter, channels))
        self.fuse = nn.Sequential(Conv1x1(2 * channels, channels), nn.BatchNorm1d(channels),
                                  nn.ReLU(), Conv1x1(channels, channels))

    def forward(self, f: Tensor) -> Tensor:
        w = torch.tanh(torch.relu(self.weight_conv(f)))                 # (B, 1, N)
        w = w / w.sum(dim=2, keepdim=True).clamp_min(1e-6)
        g = F.normalize(self.bottleneck((f * w).sum(dim=2, keepdim=True)), dim=1)  # (B, C, 1)
        orth = f - (f * g).sum(dim=1, keepdim=True) * g
        return f + self.fuse(torch.cat([orth, g.expand_as(f)], dim=1))
