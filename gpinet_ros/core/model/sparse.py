"""Exact attention under a sparse spatial-consistency mask (inference only).

SCNonLocal's logits are M_sc[i, j] * q_i . k_j, and M_sc = max(0, 1 - (d_s - d_t)^2 /
sigma_d^2) is zero for every pair that is not length-consistent: 2% of the N x N entries on
outdoor LiDAR correspondences, 11% indoor (bundled pairs, profile budgets). Where M_sc = 0 the
logit is exactly 0, so with S_i the nonzero columns of row i and any shift m_i,

    sum_j exp(l_ij - m_i) v_j = sum_{j in S_i} (exp(l_ij - m_i) - exp(-m_i)) v_j
                                + exp(-m_i) sum_j v_j

and likewise for the softmax denominator (v_j = 1). One sparse matrix W of those weights gives
the dense result with O(nnz C) work: logits by sampled matmul on the mask's pattern, W @ [v | 1]
by sparse-dense matmul. Same numbers as the dense path to float rounding; no retraining.

The factor exp(-m_i) is common to numerator and denominator, so m_i = 0 serves (W = expm1(l),
no per-row pass) whenever no exp can overflow and every row keeps enough masked-out terms that
the sum over all v_j does not cancel badly; otherwise m_i = max(0, max_S l_ij), as softmax does.
"""

from __future__ import annotations

from dataclasses import dataclass
import warnings

import torch
from torch import Tensor

# The sparse path is taken while M_sc has at most MAX_DENSITY of N^2 and at most
# MAX_NONZEROS nonzeros. Measured with benchmarks/bench_model.py (2 threads, shipped model,
# wall): at N = 2500 sparse wins at every density tried (103 against 193 ms at 2.6%, 139
# against 189 at 10%); at N = 5000 it wins at 6.7% (1.7 M nonzeros: 451 against 756 ms) and
# loses at 11% (2.75 M: 712 against 549), where k and v no longer stay in cache for the
# scattered reads.
MAX_DENSITY = 0.35
MAX_NONZEROS = 2_000_000
# Rows sampled (every SAMPLE_STEP-th) to estimate the density before the full extraction.
SAMPLE_STEP = 16


@dataclass
class SparseCompatibility:
    """M_sc (B, N, N) together with its nonzero pattern as one CSR matrix per batch element."""

    dense: Tensor                 # (B, N, N), still used by the NSM and shape checks
    csr: list[Tensor]             # B sparse CSR (N, N) holding M_sc's nonzero values
    rows: list[Tensor]            # B (nnz,) row index of every stored value
    max_row: list[int]            # B, the most nonzeros in one row

    @property
    def shape(self) -> torch.Size:
        return self.dense.shape


def sparse_compatibility(m_sc: Tensor,
                         max_density: float | None = None) -> SparseCompatibility | None:
    """The sparse form of m_sc (B, N, N), or None when it has more nonzeros than
    max_density (default MAX_DENSITY) of N^2 or MAX_NONZEROS, or autograd is recording
    (training keeps the dense path, whose backward is standard)."""
    max_density = MAX_DENSITY if max_density is None else max_density
    if torch.is_grad_enabled() or m_sc.is_cuda or max_density <= 0:
        return None
    b, n, _ = m_sc.shape
    limit = min(max_density * n * n, MAX_NONZEROS)
    sample = m_sc[:, ::SAMPLE_STEP]                   # cheap estimate: skip the extraction
    if float((sample > 0).sum()) * n / (b * sample.shape[1]) > 1.2 * limit:
        return None
    csr, rows, max_row = [], [], []
    for m in m_sc:
        flat = m.reshape(-1).gt(0).nonzero().squeeze(1)                # row-major order
        if flat.numel() > limit:
            return None
        row = torch.div(flat, n, rounding_mode='floor')
        counts = torch.bincount(row, minlength=n)
        crow = torch.zeros(n + 1, dtype=torch.int64)
        torch.cumsum(counts, 0, out=crow[1:])
        values = m.reshape(-1).take(flat)
        with warnings.catch_warnings():    # "sparse CSR support is in beta": we use the core ops
            warnings.simplefilter('ignore', UserWarning)
            csr.append(torch.sparse_csr_tensor(crow, flat - row * n, values, (n, n)))
        rows.append(row)
        max_row.append(int(counts.max()))
    return SparseCompatibility(m_sc, csr, rows, max_row)


# The unshifted weights are used while exp(l) stays far from float32's overflow and every row
# has at least half of its entries masked out (a denominator >= N / 2 absorbs the rounding of
# sum_j v_j - sum_S v_j).
UNSHIFTED_MAX_LOGIT = 60.0
UNSHIFTED_MAX_ROW_SHARE = 0.5


def sparse_attention(q: Tensor, k: Tensor, v: Tensor, mask: SparseCompatibility) -> Tensor:
    """layers.attention's result for q, k, v (B, C, N) masked by mask's M_sc: (B, C, N)."""
    b, c, n = q.shape
    out = []
    for i in range(b):
        m = mask.csr[i]
        qk = torch.sparse.sampled_addmm(m, q[i].t().contiguous(), k[i].contiguous(), beta=0.0)
        logits = qk.values().mul_(m.values())                              # l_ij on S_i
        vt = torch.cat([v[i].t(), torch.ones(n, 1, dtype=v.dtype)], dim=1)  # (N, C + 1)
        peak = float(logits.max()) if logits.numel() else 0.0
        if mask.max_row[i] <= UNSHIFTED_MAX_ROW_SHARE * n and peak <= UNSHIFTED_MAX_LOGIT:
            w, base = torch.special.expm1(logits), None                     # m_i = 0
        else:                                  # m_i = max(0, max_S l_ij): every exp <= 1
            row = mask.rows[i]
            shift = torch.zeros(n, dtype=q.dtype).scatter_reduce_(0, row, logits, 'amax')
            base = torch.exp(-shift)                                       # exp(0 - m_i)
            w = torch.exp(logits.sub_(shift.index_select(0, row)))
            w.sub_(base.index_select(0, row))
        weights = torch.sparse_csr_tensor(m.crow_indices(), m.col_indices(), w, (n, n))
        acc = torch.sparse.mm(weights, vt)                                 # num | den
        total = vt.sum(dim=0)
        acc = acc.add_(total) if base is None else acc.addr_(base, total)
        out.append((acc[:, :c] / acc[:, c:]).t())
    return torch.stack(out)
