"""GPINet: contextual embedding, two-pass progressive guidance, OI, GFA and DMG.

PG-Net is the same network with use_oi = use_gfa = use_dmg = False.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .config import ModelConfig
from .dmg import DMGBlock
from .embedding import ContextualEmbedding
from .gfa import GFABlock
from .layers import ClassificationHead, Conv1x1, spatial_consistency
from .oi import OIBlock
from .sparse import sparse_compatibility


def input_channels(config: ModelConfig) -> int:
    """Channels of the embedding's input: xyz of both halves, and the spectral score."""
    return 6 + int(config.spectral_input)


@torch.no_grad()
def spectral_channel(m_sc: Tensor, src: Tensor) -> Tensor:
    """(B, N, N) dense M_sc, (B, N, 3) centred source -> (B, 1, N): the network-free inlier
    score (nsm.spectral_scores), an input rather than something to learn (no gradient). Its
    maximum is the source's RMS radius, so that it enters the stem on the coordinates' scale:
    at [0, 1] a fine-tune (Adam, weight steps ~lr) could not make it matter against them."""
    from gpinet_ros.core.nsm import spectral_scores   # lazy, as in _pass1_residuals

    s = spectral_scores(m_sc, relative=True)
    radius = src.square().sum(-1).mean(1, keepdim=True).sqrt()          # (B, 1)
    return (s * radius).unsqueeze(1)


def centre_halves(corr: Tensor) -> tuple[Tensor, Tensor]:
    """(B, N, 6) raw xyz pairs -> src, tgt (B, N, 3), each centred by its own mean."""
    src, tgt = corr[..., :3], corr[..., 3:]
    return src - src.mean(dim=1, keepdim=True), tgt - tgt.mean(dim=1, keepdim=True)


class GPINet(nn.Module):
    """Inlier logits and features for correspondences: corr (B, N, 6) -> dict.

    Output keys: 'logits' (B, N) of the last pass (the supervised one), 'logits1' (B, N) of
    pass 1, 'feats' (B, N, C) last-pass features L2-normalised over C, 'residuals' (B, N)
    pass-1 hypothesis residuals in metres (zeros with num_passes = 1). Both passes share
    the embedding and head weights.
    """

    def __init__(self, config: ModelConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = (config or ModelConfig()).validate()
        c, inputs = cfg.channels, input_channels(cfg)
        self.embedding = ContextualEmbedding(c, cfg.num_layers, cfg.groups,
                                             cfg.attention_reduction, inputs)
        self.head = ClassificationHead(c, cfg.head_channels)
        self.guide = Conv1x1(inputs + 1, inputs)           # cat(x, r) -> embedding input
        self.oi = OIBlock(c) if cfg.oi_enabled else None
        self.gfa = GFABlock(c, cross=cfg.cross_enabled) if cfg.use_gfa else None
        self.dmg = DMGBlock(c, cfg.groups) if cfg.use_dmg else None
        self.nsm_sigma = nn.Parameter(torch.ones(()))      # feature-compatibility sigma

    # --- public interface --------------------------------------------------------------------

    def forward(self, corr: Tensor, m_sc: Tensor | None = None) -> dict[str, Tensor]:
        """m_sc: corr's spatial consistency at config.sigma_d (B, N, N) when the caller has
        it (the pipeline builds it for the NSM anyway); computed here otherwise."""
        if corr.dim() != 3 or corr.shape[-1] != 6 or corr.shape[1] < 2:
            raise ValueError(f'corr must be (B, N >= 2, 6), got {tuple(corr.shape)}')
        b, n, _ = corr.shape
        if m_sc is not None and m_sc.shape != (b, n, n):
            raise ValueError(f'm_sc must be {(b, n, n)}, got {tuple(m_sc.shape)}')
        src, tgt = centre_halves(corr)
        x = torch.cat([src, tgt], dim=-1).transpose(1, 2)             # (B, 6, N)
        if m_sc is None:
            m_sc = spatial_consistency(src, tgt, self.config.sigma_d)  # (B, N, N)
        if self.config.spectral_input:
            x = torch.cat([x, spectral_channel(m_sc, src)], dim=1)    # (B, 7, N)
        # At inference the attention masks take M_sc's sparse form when it pays (built once).
        sparse = sparse_compatibility(m_sc)
        mask = m_sc if sparse is None else sparse
        f1 = self.embedding(x, mask)
        if self.config.num_passes == 1:
            f = self._post(f1)
            logits = self.head(f)
            return {'logits': logits, 'logits1': logits, 'feats': self._norm(f),
                    'residuals': torch.zeros_like(logits)}
        logits1 = self.head(f1)
        residuals = self._pass1_residuals(src, tgt, logits1, f1, m_sc)  # (B, N), detached
        x2 = self.guide(torch.cat([x, residuals.unsqueeze(1)], dim=1))
        f2 = self._post(self.embedding(x2, mask))
        return {'logits': self.head(f2), 'logits1': logits1, 'feats': self._norm(f2),
                'residuals': residuals}

    @property
    def feat_sigma(self) -> float:
        return float(self.nsm_sigma.detach().abs().clamp_min(1e-3))

    def score(self, corr: Tensor, m_sc: Tensor | None = None,
              sigma_d: float | None = None) -> tuple[Tensor, Tensor, float]:
        """Scorer slot of the pipeline: (1, N, 6) -> (inlier probabilities (1, N),
        L2-normalised features (1, N, C), feature sigma). Runs in eval/inference mode.

        m_sc: the caller's spatial compatibility of corr, built at `sigma_d`; reused only
        when that is the model's own sigma_d (the scale it was trained with).
        """
        if sigma_d != self.config.sigma_d:
            m_sc = None
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                out = self(corr, m_sc)
        finally:
            self.train(was_training)
        return torch.sigmoid(out['logits']), out['feats'], self.feat_sigma

    # --- private -----------------------------------------------------------------------------

    @staticmethod
    def _norm(f: Tensor) -> Tensor:
        return F.normalize(f, dim=1).transpose(1, 2).contiguous()      # (B, N, C)

    def _post(self, f: Tensor) -> Tensor:
        """OI -> GFA -> DMG on (B, C, N); missing blocks are skipped."""
        if self.oi is not None:
            f = self.oi(f)
        if self.gfa is None:
            return self.dmg(f, f, f) if self.dmg is not None else f
        m1, m2 = self.gfa(f)
        return self.dmg(m1, m2, f) if self.dmg is not None else 0.5 * (m1 + m2)

    @torch.no_grad()
    def _pass1_residuals(self, src: Tensor, tgt: Tensor, logits1: Tensor, f1: Tensor,
                         m_sc: Tensor) -> Tensor:
        """Best pass-1 NSM hypothesis -> |R p_s + t - p_t| (B, N) in metres.

        Residuals are invariant to the per-half centring, so centred clouds are used.
        Training seeds are the top scores; inference seeds go through NMS (as released).
        """
        from gpinet_ros.core import nsm   # lazy: keeps model import light and cycle-free
        cfg = self.config
        scores = torch.sigmoid(logits1.detach())
        feats = self._norm(f1.detach())
        seeds = nsm.select_seeds(scores, src, radius=cfg.inlier_threshold, ratio=cfg.seed_ratio,
                                 max_seeds=cfg.max_seeds, nms=not self.training)
        result = nsm.two_stage_nsm(src, tgt, scores, seeds, feats=feats,
                                   feat_sigma=self.feat_sigma, k1=cfg.k1, k2=cfg.k2,
                                   inlier_threshold=cfg.inlier_threshold, sigma_d=cfg.sigma_d,
                                   power_iterations=cfg.power_iterations, M_sc=m_sc)
        return nsm.residuals(result.transform.to(src.dtype), src, tgt)
