"""Parameters and CPU inference latency of the deterministic completers' networks.

For U-Net, PConv-UNet and (when :mod:`flatlands.networks.lama` is present) LaMa's generator,
at the ``paper`` preset on 256 x 256 inputs and at the ``cpu`` preset on the CPU training
resolution (:meth:`flatlands.training.config.TrainConfig.cpu`): the parameter count and the
latency per observation of one forward pass (``torch.no_grad``, eval mode) at batch 1 and
batch 16, the best of ``--repeats`` timed runs after one warm-up run. Latencies are also
printed as ratios against the U-Net at the same preset, measured in the same process.

Inputs are a realistic evidence pair [F_obs, U]: a room seen through a camera wedge.

Run: ``python benchmarks/bench_networks.py [--repeats 3] [--batch-sizes 1 16] [--threads N]``
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import time
from collections.abc import Callable

import torch
from torch import nn

from flatlands.grid import GRID_SIZE
from flatlands.inference.evidence import model_input
from flatlands.networks import PConvUNet, PConvUNetConfig, UNet, UNetConfig
from flatlands.training.config import TrainConfig


def network_builders() -> dict[str, tuple[Callable[[str], nn.Module], str]]:
    """Method name -> (preset name -> freshly initialised network, name of the network)."""
    builders: dict[str, tuple[Callable[[str], nn.Module], str]] = {
        "unet": (lambda preset: UNet(getattr(UNetConfig, preset)()), "UNet"),
        "pconv_unet": (lambda preset: PConvUNet(getattr(PConvUNetConfig, preset)()), "PConvUNet"),
    }
    if importlib.util.find_spec("flatlands.networks.lama") is not None:
        from flatlands.networks.lama import LamaConfig, LamaGenerator

        builders["lama"] = (
            lambda preset: LamaGenerator(getattr(LamaConfig, preset)()),
            "LamaGenerator",
        )
    return builders


def evidence(batch_size: int, size: int, seed: int = 0) -> torch.Tensor:
    """Model input [F_obs, U], float32 ``(batch_size, 2, size, size)``: a rectangular room
    with a furniture block, observed inside a 90-degree wedge from the bottom centre."""
    generator = torch.Generator().manual_seed(seed)
    rows, cols = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    floor = torch.zeros(batch_size, 1, size, size)
    unobserved = torch.ones(batch_size, 1, size, size)
    for n in range(batch_size):
        top, left = torch.randint(0, size // 4, (2,), generator=generator).tolist()
        floor[n, 0, top : size - top // 2, left : size - left // 2] = 1.0
        row, col = torch.randint(size // 4, size // 2, (2,), generator=generator).tolist()
        floor[n, 0, row : row + size // 8, col : col + size // 8] = 0.0
        bearing = torch.atan2(cols - size / 2, (size - 1) - rows.float())
        distance = torch.hypot(rows - (size - 1.0), cols - size / 2)
        reach = size * (0.4 + 0.4 * torch.rand((), generator=generator).item())
        seen = (bearing.abs() < math.pi / 4) & (distance < reach)
        unobserved[n, 0][seen] = 0.0
    return model_input(floor * (1 - unobserved), unobserved)


def best_latency(network: nn.Module, inputs: torch.Tensor, repeats: int) -> float:
    """Best wall time (s) of ``network(inputs)`` over ``repeats`` runs after one warm-up."""
    times = []
    with torch.no_grad():
        network(inputs)
        for _ in range(repeats):
            start = time.perf_counter()
            network(inputs)
            times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    parser.add_argument("--presets", nargs="+", default=["paper", "cpu"])
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    builders = network_builders()
    sizes = {"paper": GRID_SIZE, "cpu": TrainConfig.cpu("unet").resolution}
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU, float32, "
        f"best of {args.repeats} after 1 warm-up"
    )
    latency_columns = "".join(f"{f'ms/obs@b{b}':>14}" for b in args.batch_sizes)
    ratio_columns = "".join(f"{f'vs unet@b{b}':>14}" for b in args.batch_sizes)
    header = f"{'method':<11} {'network':<14} {'preset':<6} {'size':>5} {'params':>11}"
    print(header + latency_columns + ratio_columns)
    for preset in args.presets:
        size = sizes[preset]
        baseline: dict[int, float] = {}
        for method, (build, network_name) in builders.items():
            network = build(preset).eval()
            parameters = sum(p.numel() for p in network.parameters())
            per_observation = {}
            for batch_size in args.batch_sizes:
                seconds = best_latency(network, evidence(batch_size, size), args.repeats)
                per_observation[batch_size] = 1000.0 * seconds / batch_size
            if method == "unet":
                baseline = per_observation
            row = f"{method:<11} {network_name:<14} {preset:<6} {size:>5} {parameters:>11,d}"
            row += "".join(f"{per_observation[b]:>14.1f}" for b in args.batch_sizes)
            if baseline:
                row += "".join(
                    f"{per_observation[b] / baseline[b]:>13.2f}x" for b in args.batch_sizes
                )
            print(row, flush=True)
            del network


if __name__ == "__main__":
    main()
