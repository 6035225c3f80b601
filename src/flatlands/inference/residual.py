"""``fm_residual``: flow matching of the residual around a deterministic mean (ours, not the
paper's).

A frozen U-Net gives the mean floor probability ``mu`` of an observation; the sampler
learns the distribution of the residual ``r = x_1 - m`` between the floor signal
``x_1 = 2 F* - 1`` and the mean signal ``m = 2 mu - 1``, conditioned on ``[F_obs, U, m]``,
with the OT flow-matching path and Heun's solver (the CorrDiff recipe for weather
downscaling, applied to floor maps). A sample is ``m + r``. Where the U-Net is sure, the
residual is small and the sampler has little to learn; its work goes to the cells the mean
leaves open (behind walls, through doors), which is where the posterior has its modes.

The observed cells are clamped as in the other samplers, on the residual: their residual
target is ``e - m`` for the evidence signal ``e = 2 F_obs - 1``. Sampling is unguided by
default (s = 0, one network pass per solver stage): the condition already holds the mean.

The saved model config is the denoiser's fields, flat, plus ``mean``: the U-Net's config
(:class:`ResidualFMConfig`); ``model.safetensors`` holds both networks under the
``generator`` module (``generator.denoiser.*``, ``generator.mean.*``), so the folder is
self-contained.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from flatlands.inference.evidence import model_input
from flatlands.inference.family import (
    model_config_from_dict,
    model_config_to_dict,
    register_family,
)
from flatlands.inference.generative import HeunSamplerFamily
from flatlands.networks import UNet, UNetConfig
from flatlands.networks.denoiser import DenoiserUNet, DenoiserUNetConfig
from flatlands.sampling import CountedFunction

MEAN_FIELD = "mean"
"""The key of the mean U-Net's config in the saved model object."""


@dataclass(frozen=True)
class ResidualFMConfig:
    """The residual sampler: its denoiser (three condition channels: F_obs, U and the mean
    signal) and the mean U-Net it samples around.

    Attributes:
        network: the denoiser's architecture (``condition_channels`` must be 3).
        mean: the frozen U-Net's architecture (two input channels, one logit).
    """

    network: DenoiserUNetConfig = field(
        default_factory=lambda: DenoiserUNetConfig(condition_channels=3))
    mean: UNetConfig = field(default_factory=UNetConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.network, DenoiserUNetConfig):
            raise TypeError(f"network must be a DenoiserUNetConfig, got "
                            f"{type(self.network).__name__}")
        if not isinstance(self.mean, UNetConfig):
            raise TypeError(f"mean must be a UNetConfig, got {type(self.mean).__name__}")
        if self.network.condition_channels != 3:
            raise ValueError("the residual denoiser takes 3 condition channels (F_obs, U, "
                             f"mean), got condition_channels={self.network.condition_channels}")
        if (self.mean.in_channels, self.mean.out_channels) != (2, 1):
            raise ValueError("the mean U-Net maps [F_obs, U] to one floor logit: in_channels "
                             f"2 and out_channels 1, got {self.mean.in_channels} and "
                             f"{self.mean.out_channels}")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return (*(item.name for item in fields(DenoiserUNetConfig)), MEAN_FIELD)

    def to_dict(self) -> dict[str, Any]:
        return {**model_config_to_dict(self.network),
                MEAN_FIELD: model_config_to_dict(self.mean)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ResidualFMConfig:
        values = dict(values)
        mean = values.pop(MEAN_FIELD, None)
        mean_config = UNetConfig() if mean is None else model_config_from_dict(UNetConfig,
                                                                               dict(mean))
        network = {"condition_channels": 3, **values}
        return cls(model_config_from_dict(DenoiserUNetConfig, network), mean_config)

    @classmethod
    def paper(cls, **overrides: Any) -> ResidualFMConfig:
        """The paper's denoiser around the paper's U-Net."""
        return cls(DenoiserUNetConfig.paper(condition_channels=3, **overrides),
                   UNetConfig.paper())

    @classmethod
    def cpu(cls, **overrides: Any) -> ResidualFMConfig:
        """The cpu denoiser around the cpu U-Net (the shipped U-Net's architecture)."""
        return cls(DenoiserUNetConfig.cpu(condition_channels=3, **overrides), UNetConfig.cpu())


class ResidualDenoiser(nn.Module):
    """The denoiser and its mean U-Net in one module (``generator``).

    Forward is the denoiser's: ``(r_t, t, c) -> velocity``, ``c = [F_obs, U, m]`` float
    ``(N, 3, h, w)``. :meth:`mean_signal` runs the U-Net.
    """

    def __init__(self, config: ResidualFMConfig) -> None:
        super().__init__()
        self.denoiser = DenoiserUNet(config.network)
        self.mean = UNet(config.mean)
        self.mean.requires_grad_(False)

    def forward(self, signal: Tensor, time: Tensor, condition: Tensor) -> Tensor:
        return self.denoiser(signal, time, condition)

    def mean_signal(self, observed_floor: Tensor, unobserved: Tensor) -> Tensor:
        """``m = 2 sigmoid(U-Net) - 1``, float32 ``(N, 1, h, w)``, from float ``(N, 1, h, w)``
        evidence in {0, 1}."""
        return mean_signal_of(self.mean, observed_floor, unobserved)


@torch.no_grad()
def mean_signal_of(mean: Callable[[Tensor], Tensor], observed_floor: Tensor,
                   unobserved: Tensor) -> Tensor:
    """``m = 2 sigmoid(mean([F_obs, U])) - 1``, float32 ``(N, 1, h, w)``: the mean signal of
    a U-Net (a module, or its exported graph) from float ``(N, 1, h, w)`` evidence."""
    logits = mean(model_input(observed_floor, unobserved))
    return 2 * torch.sigmoid(logits.float()) - 1


def residual_condition(observed_floor: Tensor, unobserved: Tensor, mean_signal: Tensor
                       ) -> Tensor:
    """The denoiser's condition ``[F_obs, U, m]``, float ``(N, 3, h, w)``."""
    return torch.cat([model_input(observed_floor, unobserved), mean_signal.float()], dim=1)


@register_family
class ResidualFlowFamily(HeunSamplerFamily):
    """Flow matching of the residual around a frozen U-Net; Heun 5 steps, unguided."""

    name: ClassVar[str] = "fm_residual"
    config_class: ClassVar[type] = ResidualFMConfig
    default_steps: ClassVar[int] = 5
    """Chosen by measurement (the shipped model, K = 4, 64 procedural test observations,
    open): MES 0.1349 / 0.1331 / 0.1322 at 2 / 5 / 25 steps, first-sample IoU 0.800 /
    0.785 / 0.750; 5 steps keep the MES within 1 % of 25 at a fifth of the work."""
    default_guidance: ClassVar[float] = 0.0
    validation_steps: ClassVar[int] = 5

    @property
    def network_config(self) -> DenoiserUNetConfig:
        return self.model_config.network

    def build_modules(self) -> dict[str, nn.Module]:
        return {"generator": ResidualDenoiser(self.model_config)}

    def sampling_condition(
        self, generator: nn.Module | CountedFunction, observed_floor: Tensor,
        unobserved: Tensor,
    ) -> tuple[Tensor, Tensor | None]:
        """``([F_obs, U, m], m)``: the U-Net's mean signal ``m`` is both in the condition
        and the offset the residual path is added to (``generator`` a
        :class:`ResidualDenoiser`, or one wrapped in a
        :class:`~flatlands.sampling.CountedFunction` or in DDP)."""
        module = generator.function if isinstance(generator, CountedFunction) else generator
        module = getattr(module, "module", module)  # DDP-wrapped in training
        mean_signal = module.mean_signal(observed_floor.float(), unobserved.float())
        return residual_condition(observed_floor, unobserved, mean_signal), mean_signal
