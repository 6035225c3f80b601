"""Latency of every completion method at its shipped settings on this CPU, beside the work it
does and the quality it buys, and the front end's stages on one RGB-D frame.

**methods** — for every registered method (or ``--methods``): milliseconds per observation
of ``method.complete`` on one observation at a time (what a robot pays per frame: the K
samples, and the guided and null passes, in one batch), for K = 1 and K = 4, torch threads
1 and 2 (``--threads``), and for learned methods PyTorch and ONNX Runtime (``--runtimes``);
the median over the observations after one warm-up call. Beside it: the solver's network
evaluations per sample (NFE; the guided and null pair is one batched evaluation) and, with
``--data``, the masked energy score (MES) and best-of-4 IoU of ``flatlands evaluate`` on the
same observations (open conditioning, K = 4), and the paper's A100 latency for K = 4
(its runtime table). Learned methods use the shipped default model for the open
conditioning; a method with none uses a freshly initialised ``cpu``-preset model at 128 x 128
(``untrained``: its speed is the trained one's, it has no quality).

**frontend** — the front end's stages (:data:`flatlands.frontend.pipeline.STAGES`) on a
640 x 480 RGB-D frame of ``../shared/data/rgbd/nyu`` with the geometric floor, median of
``--repeats`` runs, at each thread count.

Run::

    python benchmarks/bench_latency.py --data store_proc --every 64 \\
        [--methods fm_residual unet] [--threads 1 2] [--runtimes torch onnx] \\
        [--variant fm_residual:euler:1 --variant fm_residual:heun:2]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sampling import evidence
from flatlands import zoo
from flatlands.methods import create_method, method_classes
from flatlands.methods.lama_ensemble import MEMBER_SEEDS, member_folder
from flatlands.training.checkpoint import save_model
from flatlands.training.config import TrainConfig
from flatlands.training.loop import build_objective

PAPER_A100_MS = {"unet": 81, "pconv_unet": 68, "lama": 63, "lama_ensemble": 136,
                 "diffusion": 1745, "flow_matching": 3377, "fm_xattn": 6661}
"""The paper's per-observation latency on one A100 (K = 4 for the stochastic methods)."""

NYU = Path(__file__).resolve().parents[2] / "shared" / "data" / "rgbd" / "nyu"
UNTRAINED_RESOLUTION = 128


@dataclass
class Model:
    """Where a method's weights come from for the benchmark."""

    checkpoint: str | None
    label: str
    trained: bool


def _untrained(name: str, scratch: Path) -> Path:
    """A freshly initialised cpu-preset model folder (a LaMa ensemble: four members;
    ``fm_residual`` always ships, as it needs a trained U-Net)."""
    method = "lama" if name == "lama_ensemble" else name
    config = TrainConfig.cpu(method, resolution=UNTRAINED_RESOLUTION)
    objective = build_objective(config)
    torch.manual_seed(0)
    if name != "lama_ensemble":
        return save_model(scratch / name / "best", objective, objective.build_modules(),
                          config.resolution, config)
    for seed in MEMBER_SEEDS:
        torch.manual_seed(seed)
        save_model(member_folder(scratch / name, seed) / "best", objective,
                   objective.build_modules(), config.resolution, config)
    return scratch / name


def _model(name: str, scratch: Path) -> Model:
    if not method_classes()[name].needs_checkpoint:
        return Model(None, "–", True)
    shipped = zoo.default_model(name, "open")
    if shipped is not None:
        return Model(str(shipped.folder), shipped.id, True)
    return Model(str(_untrained(name, scratch)), "untrained", False)


def _milliseconds(method, observed_floor: np.ndarray, unobserved: np.ndarray,
                  samples: int, budget_s: float) -> float:
    """Median ms of ``complete`` on one observation at a time (after one warm-up), over the
    observations or as many as fit in ``budget_s`` seconds (at least one)."""
    method.complete(observed_floor[:1], unobserved[:1], samples, seed=0)
    times: list[float] = []
    for index in range(len(observed_floor)):
        started = time.perf_counter()
        method.complete(observed_floor[index:index + 1], unobserved[index:index + 1], samples,
                        seed=index)
        times.append(time.perf_counter() - started)
        if sum(times) > budget_s:
            break
    return 1e3 * statistics.median(times)


def _nfe(method) -> int:
    if hasattr(method, "nfe"):
        return int(method.nfe)
    if hasattr(method, "size"):  # an ensemble: one forward per member
        return 1
    return 1 if method_classes()[method.name].needs_checkpoint else 0


def _evidence(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray, str]:
    """The timed observations: the scored subset of ``--data`` (open conditioning), else
    synthetic wedge views."""
    if args.data is None:
        observed_floor, unobserved = evidence(args.observations)
        return observed_floor, unobserved, f"{args.observations} synthetic wedge views"
    from flatlands.evaluation.runner import subset_indices
    from flatlands.io.data import open_observations
    from flatlands.observation import model_unobserved

    observations = open_observations(args.data, split=args.split)
    chosen = [observations[i] for i in subset_indices(len(observations), args.observations,
                                                      args.every)]
    observed_floor = np.stack([obs.observed_floor for obs in chosen])
    unobserved = model_unobserved(np.stack([obs.unobserved for obs in chosen]),
                                  np.stack([obs.valid for obs in chosen]), "open")
    return observed_floor, unobserved, f"{len(chosen)} observations of {args.data}"


def _quality(name: str, model: Model, args: argparse.Namespace, out: Path,
             sampler: dict | None = None) -> tuple[str, str]:
    """MES and best-of-4 IoU of ``flatlands evaluate`` on the timed observations."""
    if args.data is None or not model.trained:
        return "–", "–"
    from flatlands.evaluation.runner import evaluate
    from flatlands.evaluation.sources import method_source

    source = method_source(name, model.checkpoint, 4, 0, "open", **(sampler or {}))
    tag = name + "".join(f"-{value}" for value in (sampler or {}).values())
    summary = evaluate(args.data, source, out / tag, split=args.split, every=args.every,
                       limit=args.observations, progress=False)
    group = "ID" if summary["n_id"] else "OOD"
    best = summary["fidelity"][group]["iou"][0]
    mes = summary["first_sample"]["mes"][0] if method_classes()[name].stochastic else None
    return ("–" if mes is None else f"{mes:.3f}"), f"{best:.3f}"


def bench_methods(args: argparse.Namespace) -> list[dict]:
    observed_floor, unobserved, described = _evidence(args)
    print(f"timed on {described}; ms per observation, one observation at a time, median")
    columns = [f"K={k} {runtime} {threads}t" for k in (1, 4) for runtime in args.runtimes
               for threads in args.threads]
    print("| method | model | NFE/sample | " + " | ".join(columns)
          + " | MES | best-of-4 IoU | paper A100, K=4 |")
    print("|---|---|---|" + "---|" * len(columns) + "---|---|---|")
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        scratch_path = Path(scratch)
        rows_to_time = [(name, {}) for name in args.methods] + [
            (name, {"solver": solver, "steps": int(steps)})
            for name, solver, steps in (text.split(":") for text in args.variant)]
        for name, sampler in rows_to_time:
            model = _model(name, scratch_path)
            learned = method_classes()[name].needs_checkpoint
            cells, nfe = [], 0
            for samples in (1, 4):
                for runtime in args.runtimes:
                    for threads in args.threads:
                        if runtime != "torch" and not learned:
                            cells.append("–")
                            continue
                        torch.set_num_threads(threads)
                        options = ({"device": "cpu", "runtime": runtime, **sampler} if learned
                                   else {})
                        method = create_method(name, model.checkpoint, conditioning="open",
                                               **options)
                        nfe = _nfe(method)
                        ms = _milliseconds(method, observed_floor, unobserved, samples,
                                           args.budget_s)
                        cells.append(f"{ms:.0f}")
            torch.set_num_threads(max(args.threads))
            mes, best = _quality(name, model, args, scratch_path / "evals", sampler)
            paper = None if sampler else PAPER_A100_MS.get(name)
            label = name + (f" [{sampler['solver']} {sampler['steps']}]" if sampler else "")
            print(f"| {label} | {model.label} | {nfe} | " + " | ".join(cells)
                  + f" | {mes} | {best} | {'–' if paper is None else paper} |", flush=True)
            rows.append({"method": label, "model": model.label, "nfe": nfe,
                         **dict(zip(columns, cells, strict=True)), "mes": mes,
                         "best_of_4_iou": best, "paper_a100_ms": paper})
    return rows


def bench_frontend(args: argparse.Namespace) -> list[dict]:
    from flatlands.frontend.depth_io import load_depth
    from flatlands.frontend.intrinsics import Intrinsics
    from flatlands.frontend.pipeline import STAGES, observe_frame

    cameras = NYU / "cameras.json"
    if not cameras.is_file():
        print(f"front end: skipped ({NYU} is absent: the shared test data)")
        return []
    described = json.loads(cameras.read_text())
    frame = described["frames"][0]
    depth_file = NYU / frame["depth"]
    depth = load_depth(depth_file, float(described["depth_scale"]))
    intrinsics = Intrinsics(*(float(frame[key]) for key in ("fx", "fy", "cx", "cy")),
                            int(frame["width"]), int(frame["height"]))
    print(f"\nfront end on {depth_file.name} ({depth.shape[1]} x {depth.shape[0]}, geometric "
          f"floor), ms, median of {args.repeats}")
    print("| threads | " + " | ".join(STAGES) + " | total |")
    print("|---|" + "---|" * (len(STAGES) + 1))
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        runs = [observe_frame(None, depth, intrinsics, floor="geometric").timings
                for _ in range(args.repeats)]
        medians = {stage: 1e3 * statistics.median(run[stage] for run in runs)
                   for stage in STAGES}
        total = 1e3 * statistics.median(sum(run.values()) for run in runs)
        print(f"| {threads} | " + " | ".join(f"{medians[s]:.1f}" for s in STAGES)
              + f" | {total:.1f} |")
        rows.append({"threads": threads, **medians, "total": total})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--methods", nargs="+", default=None,
                        help="methods to time (default: every registered one)")
    parser.add_argument("--data", default=None, help="data set: time and score its subset")
    parser.add_argument("--split", default="test")
    parser.add_argument("--every", type=int, default=64, help="every K-th observation")
    parser.add_argument("--observations", type=int, default=16, help="at most N observations")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--runtimes", nargs="+", default=["torch", "onnx"],
                        choices=["torch", "onnx"])
    parser.add_argument("--repeats", type=int, default=5, help="front end: runs per figure")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME:SOLVER:STEPS",
                        help="also time a sampler at other settings, e.g. fm_residual:euler:1 "
                        "(repeatable)")
    parser.add_argument("--budget-s", type=float, default=15.0,
                        help="time at most this many seconds per cell (at least one call)")
    parser.add_argument("--skip-frontend", action="store_true")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args()
    if args.methods is None:
        args.methods = list(method_classes())
    unknown = sorted(set(args.methods) - set(method_classes()))
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; registered: {', '.join(method_classes())}")
    rows = {"methods": bench_methods(args)}
    if not args.skip_frontend:
        rows["frontend"] = bench_frontend(args)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
