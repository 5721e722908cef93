"""Does an exported model still say what the float model says? Max |dp| and decision agreement.

The reference is the trained float GONet+T exactly as the nets compute it (``walkaid.nets``);
the candidate is any object with the exported ``step(x, h, c)`` (the saved and reloaded file).
Both run the same held-out sequences with their own LSTM state carried from frame to frame.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from walkaid.errors import UserError
from walkaid.metrics import called_traversable
from walkaid.nets import FeatureExtractor, residual_energies

MAX_ABS_DP = 0.02  # largest allowed |p_exported - p_float| on any frame
MAX_FLIP_FRACTION = 0.01  # largest allowed share of frames whose decision at p = 0.5 differs


@dataclass
class Verification:
    frames: int
    max_abs_dp: float
    mean_abs_dp: float
    p99_abs_dp: float
    decision_flips: int
    flip_fraction: float
    max_abs_denergy: float
    max_abs_dp_allowed: float
    max_flip_fraction_allowed: float
    # what the float model itself says on these frames: agreement on frames all called one way says little
    called_traversable_fraction: float = float("nan")
    p_range: tuple[float, float] = (float("nan"), float("nan"))

    def as_dict(self) -> dict:
        def rounded(v):
            return round(v, 6) if isinstance(v, float) else [rounded(x) for x in v] if isinstance(v, tuple) else v

        return {k: rounded(v) for k, v in asdict(self).items()}

    @property
    def passed(self) -> bool:
        return self.max_abs_dp <= self.max_abs_dp_allowed and self.flip_fraction <= self.max_flip_fraction_allowed


def reference_outputs(nets: dict[str, torch.nn.Module], sequences: list[list[torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
    """p (N,) and energies (N, 3) of the float nets over the sequences."""
    extractor = FeatureExtractor(nets["gen"], nets["invgen"], nets["dis"]).eval()
    head = nets["temporal"].eval()
    ps, energies = [], []
    with torch.no_grad():
        for seq in sequences:
            state = head.initial_state()
            for x in seq:
                features = extractor(x)
                p, state = head.step(features, state)
                ps.append(p.reshape(1))
                energies.append(residual_energies(features.residual))
    return torch.cat(ps), torch.cat(energies)


def candidate_outputs(module, sequences: list[list[torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
    """p (N,) and energies (N, 3) of an exported module (its ``initial_state`` and ``step``)."""
    ps, energies = [], []
    with torch.no_grad():
        for seq in sequences:
            h, c = module.initial_state()
            for x in seq:
                p, h, c, e, _ = module.step(x, h, c)
                ps.append(p.reshape(1))
                energies.append(e)
    return torch.cat(ps), torch.cat(energies)


def compare(
    reference: tuple[torch.Tensor, torch.Tensor],
    candidate: tuple[torch.Tensor, torch.Tensor],
    max_abs_dp: float = MAX_ABS_DP,
    max_flip_fraction: float = MAX_FLIP_FRACTION,
) -> Verification:
    (p_ref, e_ref), (p, e) = reference, candidate
    dp = (p - p_ref).abs()
    flips = int((called_traversable(p.numpy()) != called_traversable(p_ref.numpy())).sum())
    return Verification(
        frames=int(p.numel()),
        max_abs_dp=float(dp.max()),
        mean_abs_dp=float(dp.mean()),
        p99_abs_dp=float(torch.quantile(dp, 0.99)),
        decision_flips=flips,
        flip_fraction=flips / p.numel(),
        max_abs_denergy=float((e - e_ref).abs().max()),
        max_abs_dp_allowed=max_abs_dp,
        max_flip_fraction_allowed=max_flip_fraction,
        called_traversable_fraction=float(called_traversable(p_ref.numpy()).mean()),
        p_range=(float(p_ref.min()), float(p_ref.max())),
    )


def require(result: Verification, what: str) -> None:
    """UserError unless the exported model agrees with the float model within the allowed figures."""
    if not result.passed:
        raise UserError(
            f"{what} disagrees with the float model on {result.frames} held-out frames: max |dp| {result.max_abs_dp:.4f} "
            f"(allowed {result.max_abs_dp_allowed}; p99 {result.p99_abs_dp:.4f}), decision at 0.5 differs on {result.decision_flips} frames "
            f"({100 * result.flip_fraction:.1f}%, allowed {100 * result.max_flip_fraction_allowed:.1f}%); nothing written"
        )
