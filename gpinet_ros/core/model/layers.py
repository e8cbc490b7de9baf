"""Shared building blocks on (B, C, N) feature maps: pre-activation conv, attention, shuffle."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .sparse import SparseCompatibility, sparse_attention

IN_EPS = 1e-3   # InstanceNorm eps used throughout PG-Net / GPI-Net


class Conv1x1(nn.Conv1d):
    """1x1 Conv1d computed as a matmul: (B, c_in, N) -> (B, c_out, N).

    Same parameters (and state-dict names) as nn.Conv1d(c_in, c_out, 1); ~3x faster on CPU
    for the small widths used here, where the convolution path is overhead-bound.
    """

    def __init__(self, c_in: int, c_out: int, bias: bool = True) -> None:
        super().__init__(c_in, c_out, 1, bias=bias)

    def forward(self, x: Tensor) -> Tensor:
        y = torch.matmul(self.weight.squeeze(-1), x)
        return y if self.bias is None else y + self.bias.unsqueeze(-1)


def channel_shuffle(x: Tensor, groups: int) -> Tensor:
    """(B, C, N) -> (B, C, N) with channels interleaved across `groups`."""
    b, c, n = x.shape
    return x.view(b, groups, c // groups, n).transpose(1, 2).reshape(b, c, n)


def channel_stats(x: Tensor, dim: int) -> tuple[Tensor, Tensor]:
    """Mean and std along `dim` (kept); eps inside the sqrt keeps the gradient finite."""
    mean = x.mean(dim=dim, keepdim=True)
    var = (x - mean).pow(2).mean(dim=dim, keepdim=True)
    return mean, torch.sqrt(var + 1e-6)


def instance_batch_norm(x: Tensor, inorm: nn.InstanceNorm1d, bn: nn.BatchNorm1d) -> Tensor:
    """bn(inorm(x)) for a non-affine IN; in eval mode one pass, BN's running statistics
    folded into the IN's affine (same result, one N-sized pass and kernel fewer)."""
    if bn.training or inorm.affine or bn.running_var is None:
        return bn(inorm(x))
    scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
    return F.instance_norm(x, weight=scale, bias=bn.bias - bn.running_mean * scale,
                           eps=inorm.eps)


class PreActBlock(nn.Module):
    """IN -> BN -> ReLU -> 1x1 Conv: (B, c_in, N) -> (B, c_out, N)."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.inorm = nn.InstanceNorm1d(c_in, eps=IN_EPS)
        self.bn = nn.BatchNorm1d(c_in)
        self.conv = Conv1x1(c_in, c_out)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(torch.relu(instance_batch_norm(x, self.inorm, self.bn)))


class ChannelAttention(nn.Module):
    """Gate per channel from mean and std over N: (B, C, N) -> (B, C, 1) in (0, 1)."""

    def __init__(self, channels: int, reduction: int = 16) -> None:
        super().__init__()
        hidden = max(channels // reduction, 1)
        self.fc1 = Conv1x1(channels, hidden, bias=False)
        self.fc2 = Conv1x1(hidden, channels, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        mean, std = channel_stats(x, dim=2)
        return torch.sigmoid(self.fc2(torch.relu(self.fc1(mean)))
                             + self.fc2(torch.relu(self.fc1(std))))


class SpatialAttention(nn.Module):
    """Gate per correspondence from mean and std over C: (B, C, N) -> (B, 1, N) in (0, 1)."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = Conv1x1(2, 1)

    def forward(self, x: Tensor) -> Tensor:
        mean, std = channel_stats(x, dim=1)
        return torch.sigmoid(self.conv(torch.cat([mean, std], dim=1)))


class ClassificationHead(nn.Module):
    """Conv C -> h, ReLU, h -> h, ReLU, h -> 1: (B, C, N) -> logits (B, N)."""

    def __init__(self, channels: int, hidden: int = 32) -> None:
        super().__init__()
        self.mlp = nn.Sequential(Conv1x1(channels, hidden), nn.ReLU(),
                                 Conv1x1(hidden, hidden), nn.ReLU(), Conv1x1(hidden, 1))

    def forward(self, x: Tensor) -> Tensor:
        return self.mlp(x).squeeze(1)


def spatial_consistency(src: Tensor, tgt: Tensor, sigma_d: float) -> Tensor:
    """M_sc = clamp(1 - (D_s - D_t)^2 / sigma_d^2, 0): (B, N, 3) x2 -> (B, N, N), no grad.

    The same matrix (same code) as the NSM's, so the pipeline can hand its own to the model.
    """
    from gpinet_ros.core.nsm import spatial_compatibility   # lazy: nsm stays model-free
    with torch.no_grad():
        return spatial_compatibility(src, tgt, sigma_d)


# Logits per block of query rows (2 MiB of float32, split between the threads): small enough
# to stay in cache between the matmul, the mask, the softmax and the second matmul. At
# inference the N x N passes over memory, not the arithmetic, are what cost on a CPU
# (benchmarks/bench_model.py; 2^18..2^19 measured best at N = 2500 and 5000).
ATTENTION_TILE = 1 << 19


def _block_rows(q: Tensor) -> int:
    """Query rows per block; all of them when autograd keeps every block's logits anyway."""
    b, _, n = q.shape
    if torch.is_grad_enabled() and q.requires_grad:
        return n
    return max(1, min(n, ATTENTION_TILE // (b * n)))


def attention(q: Tensor, k: Tensor, v: Tensor,
              m_sc: Tensor | SparseCompatibility | None = None) -> Tensor:
    """msg_i = sum_j A[i, j] v_j with A = softmax_j(M[i, j] * q_i . k_j): (B, C, N).

    q, k, v (B, C, N) (scale q for a temperature); m_sc (B, N, N), its sparse form (exact,
    see sparse.py) or None (no mask). Rows of A are independent, so blocks of them give the
    one-shot result without an N x N tensor.
    """
    if isinstance(m_sc, SparseCompatibility):
        return sparse_attention(q, k, v, m_sc)
    qt, vt = q.transpose(1, 2), v.transpose(1, 2)                     # (B, N, C)
    step, out = _block_rows(q), []
    for s in range(0, qt.shape[1], step):
        logits = torch.bmm(qt[:, s:s + step], k)                       # (B, rows, N)
        if m_sc is not None:
            logits = logits.mul_(m_sc[:, s:s + step])
        out.append(torch.bmm(torch.softmax(logits, dim=-1), vt))       # (B, rows, C)
    return (out[0] if len(out) == 1 else torch.cat(out, dim=1)).transpose(1, 2)


def attention_transposed(q: Tensor, k: Tensor, v: Tensor) -> Tensor:
    """out_j = sum_i v_i A[i, j], A = softmax_j(q_i . k_j) (GFA as released): (B, C, N).

    Blocks of rows i are softmaxed independently and their products accumulated.
    """
    qt = q.transpose(1, 2)
    step, out = _block_rows(q), None
    for s in range(0, qt.shape[1], step):
        a = torch.softmax(torch.bmm(qt[:, s:s + step], k), dim=-1)     # (B, rows, N)
        vs = v[:, :, s:s + step]
        out = torch.bmm(vs, a) if out is None else out.baddbmm_(vs, a)
    return out
