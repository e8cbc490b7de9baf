"""DMG, dual-path multi-granularity aggregation (as released), generalised to width C."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .layers import PreActBlock, channel_shuffle


def channel_pool(x: Tensor) -> Tensor:
    """AvgPool1d(2) along the channel axis: (B, C, N) -> (B, C/2, N)."""
    b, c, n = x.shape
    return x.view(b, c // 2, 2, n).mean(dim=2)


class DMGBlock(nn.Module):
    """(m1, m2, f) -> (B, C, N). Pyramids of C, C/2, C/4, C/8 channels.

    path 1 (fine to coarse on m1): s1 = h1(f1) + f1, s2 = h2(s1) + f2, s3 = h3(s2) + f3,
    s4 = h4(s3) + f4; path 2 (coarse to fine, starting from m1's coarsest level as released):
    s5 = h5(f4) + f8, s6 = h6(s5) + f7, s7 = h7(s6) + f6, s8 = h8(s7) + f5;
    out = shuffle(preact(cat(s1 + s8, s2 + s7, s3 + s6, s4 + s5)) + f), 15C/8 -> C.
    """

    def __init__(self, channels: int, groups: int = 4) -> None:
        super().__init__()
        c = [channels, channels // 2, channels // 4, channels // 8]
        self.groups = groups
        self.down = nn.ModuleList([PreActBlock(c[0], c[0]), PreActBlock(c[0], c[1]),
                                   PreActBlock(c[1], c[2]), PreActBlock(c[2], c[3])])
        self.up = nn.ModuleList([PreActBlock(c[3], c[3]), PreActBlock(c[3], c[2]),
                                 PreActBlock(c[2], c[1]), PreActBlock(c[1], c[0])])
        self.fuse = PreActBlock(sum(c), channels)

    @staticmethod
    def _pyramid(x: Tensor) -> list[Tensor]:
        levels = [x]
        for _ in range(3):
            levels.append(channel_pool(levels[-1]))
        return levels

    def forward(self, m1: Tensor, m2: Tensor, f: Tensor) -> Tensor:
        p1, p2 = self._pyramid(m1), self._pyramid(m2)     # f1..f4 and f5..f8
        fine, s = [], None
        for level, h in zip(p1, self.down):
            s = h(level if s is None else s) + level
            fine.append(s)                                # s1..s4
        coarse, s = [], p1[3]
        for level, h in zip(reversed(p2), self.up):
            s = h(s) + level
            coarse.append(s)                              # s5..s8
        z = torch.cat([a + b for a, b in zip(fine, reversed(coarse))], dim=1)
        return channel_shuffle(self.fuse(z) + f, self.groups)
