"""Suite-wide settings and shared fixtures."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    """One intra-op thread: the tests' tiny workloads only lose time to OpenMP threads
    spinning on a busy 2-core machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def sampler_runs(tmp_path_factory):
    """RUNS/flow_matching/best: a tiny random flow-matching model (32 x 32), a training-run
    folder as `flatlands train` writes one."""
    from flatlands.training.checkpoint import save_model
    from flatlands.training.objectives.generative import FlowMatchingObjective

    torch.manual_seed(0)
    objective = FlowMatchingObjective.from_saved(dict(
        base_channels=8, channel_multipliers=(1, 2, 2, 2), blocks_per_level=1, norm_groups=4,
        attention_heads=2, encoder_channels=8))
    modules = objective.build_modules()
    with torch.no_grad():  # zero-initialised output layers would give one sample for all seeds
        for name, parameter in modules["generator"].named_parameters():
            if name.endswith("weight") and torch.count_nonzero(parameter) == 0:
                torch.nn.init.normal_(parameter, std=0.2)
    runs = tmp_path_factory.mktemp("runs")
    save_model(runs / "flow_matching" / "best", objective, modules, resolution=32)
    return runs
