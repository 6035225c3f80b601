"""DDP: 2 gloo processes on the CPU end with the weights of single-process training.

The test launches this file under ``python -m torch.distributed.run --nproc_per_node 2``;
run as a script, it trains the tiny recipe below (each rank takes half of every global
batch). In-process, the same config trains with one process on the same global batches.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file
from torch import nn

from flatlands.inference.evidence import model_input
from flatlands.io.release import write_release
from flatlands.observation import Observation
from flatlands.training.config import TrainConfig
from flatlands.training.loop import train
from flatlands.training.objective import Objective, masked_bce, register_objective


@dataclass(frozen=True)
class TinyDDPConfig:
    width: int = 6

    @classmethod
    def paper(cls) -> TinyDDPConfig:
        return cls(width=16)

    @classmethod
    def cpu(cls) -> TinyDDPConfig:
        return cls()


@register_objective
class TinyDDPObjective(Objective):
    """Conv - GroupNorm - ReLU - conv, masked BCE (no randomness in a step)."""

    name = "tiny_ddp_test"
    config_class = TinyDDPConfig
    trace: Path | None = None
    """If set, each step appends the number of observations and their floor-cell counts."""

    def build_modules(self):
        width = self.model_config.width
        return {"generator": nn.Sequential(
            nn.Conv2d(2, width, 3, padding=1), nn.GroupNorm(2, width), nn.ReLU(),
            nn.Conv2d(width, 1, 3, padding=1),
        )}

    def training_step(self, modules, optimizers, batch, step):
        optimizer = optimizers["generator"]
        optimizer.zero_grad(set_to_none=True)
        logits = modules["generator"](model_input(batch["observed_floor"], batch["unobserved"]))
        loss = masked_bce(logits, batch["floor"], batch["eval_mask"])
        loss.backward()
        optimizer.step()
        if self.trace is not None:
            floor_cells = batch["floor"].flatten(1).sum(1).tolist()
            with open(self.trace, "a") as stream:
                stream.write(json.dumps({"step": step, "floor_cells": floor_cells}) + "\n")
        return {"loss": float(loss.detach())}

    def predict(self, generator, observed_floor, unobserved):
        return torch.sigmoid(generator(model_input(observed_floor, unobserved)))


CONFIG = TrainConfig(method="tiny_ddp_test", resolution=16, batch_size=4, steps=5, lr=1e-2,
                     val_every=2, log_every=1, checkpoint_every=2, num_workers=0,
                     model={"width": 6})


def _observation(index: int, split: str, rng: np.random.Generator) -> Observation:
    floor = np.zeros((256, 256), dtype=bool)
    top, left = rng.integers(0, 80, 2)
    bottom, right = rng.integers(176, 256, 2)
    floor[top:bottom, left:right] = True
    valid = np.ones((256, 256), dtype=bool)
    seen = np.zeros((256, 256), dtype=bool)
    seen[144 + rng.integers(0, 32):, 48 + rng.integers(0, 32):208] = True
    return Observation(obs_id=f"{split}{index}", floor=floor, valid=valid,
                       observed_floor=floor & seen, unobserved=valid & ~seen, split=split,
                       source="ScanNet")


def test_two_gloo_processes_match_single_process_training(tmp_path):
    rng = np.random.default_rng(3)
    observations = [_observation(i, "train", rng) for i in range(7)]  # 7: epochs straddle
    observations += [_observation(i, "val", rng) for i in range(3)]  # batches
    data = tmp_path / "release"
    write_release(observations, data)

    single = tmp_path / "single"
    TinyDDPObjective.trace = tmp_path / "trace_single.jsonl"
    try:
        train(CONFIG, data, single, progress=False, device="cpu")
    finally:
        TinyDDPObjective.trace = None

    two = tmp_path / "two"
    environment = {key: value for key, value in os.environ.items()
                   if key not in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR",
                                  "MASTER_PORT")}
    environment["OMP_NUM_THREADS"] = "1"
    completed = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
         str(Path(__file__).resolve()), str(data), str(two)],
        env=environment, capture_output=True, text=True, timeout=240, check=False,
    )
    assert completed.returncode == 0, completed.stderr[-4000:]

    def trace(path: Path) -> list[list[float]]:
        return [json.loads(line)["floor_cells"] for line in path.read_text().splitlines()]

    # each rank trained on its own contiguous half of the same global batch
    whole = trace(tmp_path / "trace_single.jsonl")
    first, second = trace(two / "trace_rank0.jsonl"), trace(two / "trace_rank1.jsonl")
    assert len(whole) == len(first) == len(second) == CONFIG.steps
    for step in range(CONFIG.steps):
        assert len(first[step]) == len(second[step]) == 2
        assert first[step] + second[step] == whole[step]

    reference = load_file(str(single / "last" / "model.safetensors"))
    distributed = load_file(str(two / "last" / "model.safetensors"))
    assert reference.keys() == distributed.keys()
    for key in reference:
        torch.testing.assert_close(distributed[key], reference[key], rtol=1e-5, atol=1e-6)
    # the weights moved: matching them is not a coincidence of untrained nets
    torch.manual_seed(CONFIG.seed)  # the loop seeds like this before building the modules
    initial = TinyDDPObjective(TinyDDPConfig()).build_modules()
    assert not torch.allclose(distributed["generator.0.weight"],
                              initial["generator"][0].weight.detach(), atol=1e-3)

    def records(run: Path) -> list[dict]:
        return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]

    single_log, two_log = records(single), records(two)
    assert [record["step"] for record in single_log] == [record["step"] for record in two_log]
    for one, other in zip(single_log, two_log, strict=True):
        for key in ("loss", "val_micro_iou"):
            if key in one:
                assert abs(one[key] - other[key]) < 1e-5, (key, one, other)
    last = json.loads((two / "last" / "config.json").read_text())
    assert last["step"] == 5
    state = torch.load(two / "last" / "training_state.pt", weights_only=False)
    assert state["world_size"] == 2 and len(state["rng"]) == 2


if __name__ == "__main__":  # a rank under torch.distributed.run
    out = Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    TinyDDPObjective.trace = out / f"trace_rank{os.environ['RANK']}.jsonl"
    train(CONFIG, sys.argv[1], out, progress=False, device="cpu")
