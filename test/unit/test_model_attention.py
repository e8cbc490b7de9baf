"""Blocked and sparse attention, fused norms and reuse of the pipeline's M_sc: the fast paths
give the one-shot result."""

import sys

import pytest
import torch

from gpinet_ros.core.model import GPINet, ModelConfig, layers, load_weights, sparse
from gpinet_ros.core.nsm import spatial_compatibility
from gpinet_ros.core.resources import share_path


@pytest.fixture(autouse=True)
def _one_thread():
    torch.manual_seed(0)
    torch.set_num_threads(1)


def _rigid_pairs(n: int, scale: float, seed: int = 0) -> torch.Tensor:
    """(1, n, 6): 30% rigid inliers, the rest random targets, in a box of side `scale`."""
    g = torch.Generator().manual_seed(seed)
    src = torch.rand(n, 3, generator=g) * scale
    tgt = src @ torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) + 0.1 * scale
    out = torch.rand(n, generator=g) > 0.3
    tgt[out] = torch.rand(int(out.sum()), 3, generator=g) * scale
    return torch.cat([src, tgt], dim=1).unsqueeze(0)


def _set_tile(monkeypatch, tile: int) -> None:
    monkeypatch.setattr(layers, 'ATTENTION_TILE', tile)
    monkeypatch.setattr(sparse, 'MAX_DENSITY', 0.0)    # the dense path only


def _sparse_mask(B: int, N: int, density: float, full_row: bool = False,
                 seed: int = 0) -> torch.Tensor:
    """Non-negative (B, N, N) with about `density` nonzeros, 1 on the diagonal as in M_sc;
    row 1 only its diagonal, row 0 fully nonzero if full_row (the extremes of a row)."""
    g = torch.Generator().manual_seed(seed)
    m = torch.rand(B, N, N, generator=g)
    m = m * (torch.rand(B, N, N, generator=g) < density)
    if full_row:
        m[:, 0] = torch.rand(B, N, generator=g) + 0.1
    m[:, 1] = 0.0
    m[:, torch.arange(N), torch.arange(N)] = 1.0
    return m


@pytest.mark.parametrize('scale, full_row', [(1.0, False), (1.0, True), (12.0, False)])
def test_sparse_attention_equals_the_formula(scale, full_row):
    """Both weightings: unshifted (small logits, rows at most half nonzero) and shifted by the
    row maximum (a fully nonzero row, or logits beyond exp's safe range)."""
    B, C, N = 2, 8, 60
    q, k, v = (scale * torch.randn(B, C, N) for _ in range(3))
    m = _sparse_mask(B, N, 0.15, full_row)
    logits = q.transpose(1, 2) @ k * m
    expected = v @ torch.softmax(logits, dim=-1).transpose(1, 2)
    with torch.no_grad():
        mask = sparse.sparse_compatibility(m)
        assert mask is not None and mask.shape == m.shape
        assert mask.csr[1].values().numel() == int((m[1] > 0).sum())
        shifted = full_row or float(logits.max()) > sparse.UNSHIFTED_MAX_LOGIT
        assert (max(mask.max_row) > sparse.UNSHIFTED_MAX_ROW_SHARE * N) == full_row
        assert shifted == (scale > 1.0 or full_row)
        got = layers.attention(q, k, v, mask)
    assert torch.allclose(got, expected, atol=1e-5, rtol=1e-4)


def test_sparse_attention_of_an_empty_mask_is_the_mean():
    q, k, v = (torch.randn(1, 4, 30) for _ in range(3))
    with torch.no_grad():
        got = layers.attention(q, k, v, sparse.sparse_compatibility(torch.zeros(1, 30, 30)))
    assert torch.allclose(got, v.mean(dim=2, keepdim=True).expand_as(v), atol=1e-6)


def test_sparse_form_only_when_it_pays_and_without_autograd(monkeypatch):
    m = _sparse_mask(1, 40, 0.1)
    assert sparse.sparse_compatibility(m) is None                  # grad mode: dense path
    with torch.no_grad():
        assert sparse.sparse_compatibility(m) is not None
        assert sparse.sparse_compatibility(m, max_density=0.05) is None
        assert sparse.sparse_compatibility(torch.ones(1, 40, 40)) is None   # all compatible
        big = torch.zeros(1, 1500, 1500)
        big[:, :, :300] = 1.0                         # 20% of N^2, 450k nonzeros
        assert sparse.sparse_compatibility(big) is not None
        monkeypatch.setattr(sparse, 'MAX_NONZEROS', 400_000)
        assert sparse.sparse_compatibility(big) is None


def test_fused_instance_batch_norm_equals_two_passes():
    x = torch.randn(3, 16, 70)
    inorm = torch.nn.InstanceNorm1d(16, eps=layers.IN_EPS)
    bn = torch.nn.BatchNorm1d(16)
    with torch.no_grad():
        bn.running_mean.normal_()
        bn.running_var.uniform_(0.2, 3.0)
        bn.weight.normal_()
        bn.bias.normal_()
    bn.eval()
    with torch.no_grad():
        assert torch.allclose(layers.instance_batch_norm(x, inorm, bn), bn(inorm(x)),
                              atol=1e-5, rtol=1e-5)
    bn.train()                                         # training: batch statistics, unfused
    assert torch.equal(layers.instance_batch_norm(x, inorm, bn), bn(inorm(x)))


@pytest.mark.parametrize('masked', [True, False])
def test_blocked_attention_equals_the_formula(monkeypatch, masked):
    B, C, N = 2, 8, 50
    q, k, v = (torch.randn(B, C, N) for _ in range(3))
    m = torch.rand(B, N, N).sub_(0.5).clamp_min_(0.0) if masked else None
    tau = torch.tensor(0.7)
    logits = tau * q.transpose(1, 2) @ k
    if masked:
        logits = logits * m
    expected = v @ torch.softmax(logits, dim=-1).transpose(1, 2)     # msg_i = sum_j A_ij v_j
    expected_t = v @ torch.softmax(tau * q.transpose(1, 2) @ k, dim=-1)  # out_j = sum_i v_i A_ij
    _set_tile(monkeypatch, B * N * 7)                  # 7 rows per block: 8 blocks, one short
    assert layers._block_rows(q) == 7
    with torch.no_grad():
        got = layers.attention(tau * q, k, v, m)
        got_t = layers.attention_transposed(tau * q, k, v)
    assert torch.allclose(got, expected, atol=1e-5, rtol=1e-5)
    assert torch.allclose(got_t, expected_t, atol=1e-5, rtol=1e-5)


def test_autograd_gets_one_block():
    q = torch.randn(1, 8, 5000, requires_grad=True)
    assert layers._block_rows(q) == 5000
    with torch.no_grad():
        assert layers._block_rows(q) < 5000


def _logits(model: GPINet, corr: torch.Tensor, m_sc=None) -> torch.Tensor:
    with torch.no_grad():
        return model(corr, m_sc)['logits']


@pytest.mark.parametrize('profile, scale', [('indoor', 3.0), ('outdoor', 60.0)])
def test_shipped_weights_give_the_one_shot_logits(monkeypatch, profile, scale):
    """Blocking changes only float32 rounding: the blocked logits are as close to a float64
    evaluation as the one-shot (reference) ones, and within 5e-4 of the largest logit."""
    path = share_path('weights', f'gpinet_{profile}.pt')
    model = load_weights(path)
    corr = _rigid_pairs(600, scale)
    exact = _logits(load_weights(path).double(), corr.double()).float()
    _set_tile(monkeypatch, sys.maxsize)                # one N x N block: the reference
    ref = _logits(model, corr)
    _set_tile(monkeypatch, 600 * 16)                   # 16 query rows per block
    blocked = _logits(model, corr)
    monkeypatch.setattr(sparse, 'MAX_DENSITY', 0.35)   # the default: sparse where it pays
    with torch.no_grad():
        assert sparse.sparse_compatibility(spatial_compatibility(
            corr[..., :3], corr[..., 3:], model.config.sigma_d)) is not None
    fast = _logits(model, corr)
    ref_err = float((ref - exact).abs().max())
    for got in (blocked, fast):
        assert float((got - exact).abs().max()) <= 3.0 * ref_err + 1e-5
        assert float((got - ref).abs().max()) <= 5e-4 * float(ref.abs().max())
    # the pipeline's own M_sc (built from the raw, uncentred pairs) is reused as is
    m_sc = spatial_compatibility(corr[..., :3], corr[..., 3:], model.config.sigma_d)
    piped = _logits(model, corr, m_sc)
    assert float((piped - ref).abs().max()) <= 5e-4 * float(ref.abs().max())
    probs = model.score(corr, m_sc, model.config.sigma_d)[0]
    assert torch.allclose(probs, torch.sigmoid(ref), atol=1e-4)


def test_m_sc_is_used_only_at_the_model_scale():
    model = GPINet(ModelConfig(channels=16, num_layers=2, max_seeds=8, k1=10, k2=6)).eval()
    corr = _rigid_pairs(200, 3.0)
    own = model.score(corr)[0]
    wrong = torch.zeros(1, 200, 200)                  # a matrix that would change the result
    assert torch.equal(model.score(corr, wrong, sigma_d=0.5)[0], own)   # model sigma is 0.1
    assert not torch.allclose(model.score(corr, wrong, sigma_d=0.1)[0], own, atol=1e-3)
    with pytest.raises(ValueError, match='m_sc must be'):
        model.score(corr, torch.zeros(1, 100, 100), sigma_d=0.1)
