"""Training the spectrogram Enhancer (Section IV-C) on unpaired sparse / dense spectrograms.

The two domains are chosen by point density: training samples below the
``density_quantile`` of points per frame form S1 (sparse), the rest S2 (dense). In the
cross-position protocol only training-position samples are used; the *transductive* mode
(``EnhancerConfig.transductive``, clearly labelled in every result) also draws unlabelled
samples from other positions — labels are never used by the enhancer either way.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..configio import ConfigError, from_dict, to_dict
from ..features.featurize import density_split
from ..models.enhancer import CycleGAN, Enhancer
from ..progress import bar as progress_bar


@dataclass(frozen=True)
class EnhancerConfig:
    """CycleGAN settings; sizes chosen for CPU training (docs/models.md)."""

    ngf: int = 8
    n_blocks: int = 2
    ndf: int = 16
    lambda_cyc: float = 10.0
    lambda_idt: float = 0.5
    pool_size: int = 50
    lr: float = 2e-4
    batch_size: int = 16
    iterations: int = 250
    density_quantile: float = 0.5
    transductive: bool = False

    def __post_init__(self) -> None:
        for k in ("ngf", "n_blocks", "ndf", "batch_size", "iterations"):
            if getattr(self, k) < 1:
                raise ConfigError(f"enhancer.{k}: must be >= 1, got {getattr(self, k)}")
        if not 0.0 < self.density_quantile < 1.0:
            raise ConfigError(f"enhancer.density_quantile: must be in (0, 1), got {self.density_quantile}")
        if self.lambda_cyc < 0 or self.lambda_idt < 0:
            raise ConfigError("enhancer.lambda_cyc / lambda_idt: must be >= 0")

    @classmethod
    def from_dict(cls, data: dict[str, Any], section: str = "enhancer") -> "EnhancerConfig":
        return from_dict(cls, data, section)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)

    def generator_kwargs(self) -> dict[str, Any]:
        return {"ngf": self.ngf, "n_blocks": self.n_blocks}


def fit_enhancer(x: np.ndarray, density: np.ndarray, config: EnhancerConfig = EnhancerConfig(), seed: int = 0,
                 device: str = "cpu", progress: bool = True) -> tuple[Enhancer, dict[str, Any]]:
    """Train E (and R, A, B) on samples ``x`` (N, C, H, T) split by ``density``; returns E in eval mode
    and a log ``{"losses": [...], "num_sparse", "num_dense", "seconds", "samples_per_s"}``."""
    x = np.asarray(x, np.float32)
    if x.ndim != 4 or len(x) == 0:
        raise ValueError(f"enhancer: expected a non-empty (N, C, H, T) array, got shape {x.shape}")
    sparse, dense = density_split(density, config.density_quantile)
    if sparse.sum() < 2 or dense.sum() < 2:
        raise ValueError(f"enhancer: need >= 2 sparse and >= 2 dense samples, got {int(sparse.sum())} / {int(dense.sum())}")
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    gan = CycleGAN(x.shape[1], ngf=config.ngf, n_blocks=config.n_blocks, ndf=config.ndf, lambda_cyc=config.lambda_cyc,
                   lambda_idt=config.lambda_idt, pool_size=config.pool_size, lr=config.lr, seed=seed).to(device)
    s1 = torch.from_numpy(x[sparse]).to(device)
    s2 = torch.from_numpy(x[dense]).to(device)
    bs = config.batch_size
    it = range(config.iterations)
    bar = None
    if progress:
        it = bar = progress_bar(it, True, desc="enhancer", unit="it", leave=False)
    log: list[dict[str, float]] = []
    t0 = time.perf_counter()
    gan.train()
    for i in it:
        a = torch.randint(len(s1), (bs,), generator=gen)
        b = torch.randint(len(s2), (bs,), generator=gen)
        gan.set_input(s1[a.to(device)], s2[b.to(device)])
        losses = gan.optimize_parameters()
        if i % 20 == 0 or i == config.iterations - 1:
            log.append({"iteration": i, **losses})
            if bar is not None:
                bar.set_postfix(G=f"{losses['G']:.3f}", cyc=f"{losses['cyc']:.3f}", D=f"{losses['D_A'] + losses['D_B']:.3f}")
    seconds = time.perf_counter() - t0
    E = gan.E.eval()
    for p in E.parameters():
        p.requires_grad_(False)
    return E, {"losses": log, "num_sparse": int(sparse.sum()), "num_dense": int(dense.sum()), "seconds": seconds,
               "samples_per_s": config.iterations * bs / max(seconds, 1e-9)}


@torch.no_grad()
def apply_enhancer(E: torch.nn.Module, x: np.ndarray, batch_size: int = 512, device: str = "cpu") -> np.ndarray:
    """``E(x)`` in batches, float32 numpy."""
    out = np.empty_like(np.asarray(x, np.float32))
    E = E.to(device).eval()
    for i in range(0, len(x), batch_size):
        out[i:i + batch_size] = E(torch.from_numpy(np.ascontiguousarray(x[i:i + batch_size])).to(device)).cpu().numpy()
    return out
