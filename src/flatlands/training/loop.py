"""The training loop shared by every learned method: :func:`train`.

One run folder ``out`` holds ``last/`` (model folder + ``training_state.pt``, written every
``checkpoint_every`` steps, half-way through a run shorter than that, and at the end; see
:func:`checkpoint_due`), ``best/`` (the model folder at the peak
validation micro-IoU) and ``log.jsonl`` (one JSON object per logged step or validation).

Exact resume: the data order is a pure function of (seed, step) — the global batch of step
``s`` is positions ``[s B, (s + 1) B)`` of an endless stream of seeded per-epoch
permutations — and ``last/`` stores weights, optimizer and scheduler states, the step and
every rank's python / NumPy / torch RNG states. Rerunning :func:`train` with the same
``out`` continues from ``last/`` and ends with the weights of an uninterrupted run.
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import time
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.optim import AdamW, Optimizer
from torch.optim.lr_scheduler import LambdaLR
from torch.utils.data import DataLoader, Dataset, Sampler
from tqdm import tqdm

from flatlands.dataset import FlatLandsDataset
from flatlands.errors import FlatLandsDataError
from flatlands.files import recover_folder
from flatlands.grid import GRID_SIZE
from flatlands.inference.evidence import pool_evidence, pool_targets
from flatlands.inference.family import model_field_names
from flatlands.inference.model_folder import (
    CHECKSUM_KEY,
    CONFIG_FILE,
    TRAINING_STATE_FILE,
    load_module_state,
    read_config,
    read_weights,
)
from flatlands.metrics import confusion_counts
from flatlands.observation import model_unobserved
from flatlands.training import TrainingWarning, distributed
from flatlands.training.checkpoint import load_training_state, save_model
from flatlands.training.config import GRADIENT_CHECKPOINTING_FIELDS, TrainConfig
from flatlands.training.objective import Objective, get_objective

BATCH_MAPS: tuple[str, ...] = ("observed_floor", "unobserved", "floor", "valid", "eval_mask")
"""The float32 ``(N, 1, r, r)`` maps of a training batch."""

LOG_FILE = "log.jsonl"

RESUME_IGNORED_FIELDS: tuple[str, ...] = ("num_workers", "log_every")
"""Config fields that may change between a run and its resumption (they do not change the
trained weights)."""


# --------------------------------------------------------------------------- data


class GlobalBatchOrder:
    """The seeded data order: global batch ``s`` = stream positions ``[s B, (s + 1) B)``.

    The stream concatenates per-epoch permutations of ``range(size)``; epoch ``e``'s
    permutation comes from ``numpy.random.default_rng([seed, e])``. A pure function of
    (seed, step), so resuming at any step needs nothing but the step.
    """

    def __init__(self, size: int, batch_size: int, seed: int) -> None:
        if size < 1:
            raise ValueError("cannot order an empty data set")
        self.size, self.batch_size, self.seed = size, batch_size, seed
        self._epoch = -1
        self._permutation = np.empty(0, dtype=np.int64)

    def _permutation_of(self, epoch: int) -> np.ndarray:
        if epoch != self._epoch:
            self._permutation = np.random.default_rng([self.seed, epoch]).permutation(self.size)
            self._epoch = epoch
        return self._permutation

    def batch(self, step: int) -> list[int]:
        """Dataset indices of the global batch of ``step`` (length ``batch_size``)."""
        positions = range(step * self.batch_size, (step + 1) * self.batch_size)
        return [int(self._permutation_of(p // self.size)[p % self.size]) for p in positions]


class StepBatchSampler(Sampler[list[int]]):
    """This rank's slice of the global batches of steps ``start .. stop - 1``."""

    def __init__(self, order: GlobalBatchOrder, start: int, stop: int, part: slice) -> None:
        self.order, self.start, self.stop, self.part = order, start, stop, part

    def __len__(self) -> int:
        return max(self.stop - self.start, 0)

    def __iter__(self) -> Iterator[list[int]]:
        for step in range(self.start, self.stop):
            yield self.order.batch(step)[self.part]


@dataclass(frozen=True)
class BadItem:
    """A :class:`~flatlands.errors.FlatLandsDataError` met while reading an item, carried to
    the training process as data: torch re-raises a worker's exception as a RuntimeError
    whose text is a traceback, losing the file and the rule."""

    where: str
    rule: str


class ReportingDataset(Dataset):
    """``dataset`` whose unreadable items come back as :class:`BadItem` (see
    :func:`raise_bad_batches`), in DataLoader workers and in the training process alike."""

    def __init__(self, dataset: FlatLandsDataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> Any:
        try:
            return self.dataset[index]
        except FlatLandsDataError as error:
            return BadItem(error.where, error.rule)


def raise_bad_batches(batches: Iterable[Any]) -> Iterator[Any]:
    """``batches`` as they come, raising the FlatLandsDataError of a :class:`BadItem`."""
    for batch in batches:
        if isinstance(batch, BadItem):
            raise FlatLandsDataError(batch.where, batch.rule)
        yield batch


class PooledBatch:
    """Collate FlatLandsDataset items (canonical bool ``(256, 256)`` maps) into a training
    batch at resolution ``256 / factor``: float32 ``(N, 1, r, r)`` maps of
    :data:`BATCH_MAPS` (inputs by :func:`pool_evidence`, targets by :func:`pool_targets`)
    and ``index``, int64 ``(N,)``. ``unobserved`` is what the model is told under the
    ``conditioning`` (:func:`~flatlands.observation.model_unobserved`); ``eval_mask`` stays
    U & V. Runs in the DataLoader workers; a batch with a :class:`BadItem` is that item."""

    def __init__(self, factor: int, conditioning: str = "paper") -> None:
        self.factor, self.conditioning = factor, conditioning

    def __call__(self, items: Sequence[Mapping[str, Any] | BadItem]) -> dict[str, Tensor] | BadItem:
        bad = next((item for item in items if isinstance(item, BadItem)), None)
        if bad is not None:
            return bad

        def stack(name: str) -> Tensor:
            # NumPy stacks small bool maps without torch's intra-op thread start-up cost
            return torch.from_numpy(np.stack([np.asarray(item[name]) for item in items]))[:, None]

        unobserved = stack("unobserved")
        given = unobserved if self.conditioning == "paper" else torch.from_numpy(
            model_unobserved(unobserved.numpy(), stack("valid").numpy(), self.conditioning))
        observed_floor, unobserved_r = pool_evidence(stack("observed_floor"), given,
                                                     self.factor)
        floor, valid, eval_mask = pool_targets(stack("floor"), stack("valid"), unobserved,
                                               self.factor)
        maps = {"observed_floor": observed_floor, "unobserved": unobserved_r, "floor": floor,
                "valid": valid, "eval_mask": eval_mask}
        batch = {name: values.float() for name, values in maps.items()}
        batch["index"] = torch.tensor([int(item["index"]) for item in items], dtype=torch.int64)
        return batch


def open_split(data: str | os.PathLike[str] | Sequence[Any], split: str) -> FlatLandsDataset:
    """A split of ``data`` (release folder/zip, packed store or observation list) at 256."""
    if isinstance(data, str | os.PathLike):
        return FlatLandsDataset(Path(data), split=split, resolution=GRID_SIZE)
    return FlatLandsDataset(data, split=split, resolution=GRID_SIZE)


# --------------------------------------------------------------------------- helpers


def configure_backends(device: torch.device, deterministic: bool) -> None:
    """FP32 as in the paper (no TF32 on Ampere and later); optionally deterministic kernels."""
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False
        torch.backends.cudnn.benchmark = not deterministic
        torch.backends.cudnn.deterministic = deterministic
        if deterministic:  # cuBLAS needs a fixed workspace for reproducible reductions
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    if deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)


def seed_everything(seed: int) -> None:
    """Seed python, NumPy and torch (CPU and CUDA)."""
    random.seed(seed)
    # the legacy global NumPy RNG is seeded for code that uses it (ours uses Generators)
    np.random.seed(seed % 2**32)  # noqa: NPY002
    torch.manual_seed(seed)


def _rank_seed(seed: int, rank: int) -> int:
    """Independent RNG streams per rank after the (shared) initialisation."""
    return int(np.random.SeedSequence([seed, rank, 0x7261_6E6B]).generate_state(1)[0])


def rng_state(device: torch.device) -> dict[str, Any]:
    """This process's python, NumPy and torch RNG states."""
    state: dict[str, Any] = {"python": random.getstate(), "numpy": np.random.get_state(),  # noqa: NPY002
                             "torch": torch.get_rng_state()}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def set_rng_state(state: Mapping[str, Any], device: torch.device) -> None:
    """Restore :func:`rng_state` output."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)


def cosine_factor(total_steps: int):
    """LR multiplier after ``step`` scheduler steps: 0.5 (1 + cos(pi step / total)), no
    restarts, reaching 0 at ``total_steps``."""

    def factor(step: int) -> float:
        return 0.5 * (1.0 + math.cos(math.pi * min(step, total_steps) / total_steps))

    return factor


def checkpoint_due(done: int, steps: int, every: int) -> bool:
    """Whether ``last/`` is written after ``done`` of ``steps`` steps: every ``every`` steps,
    at the end, and half-way (step ``steps // 2``) when the run is shorter than ``every``,
    so that a run killed before its end can always resume."""
    halfway = steps // 2 if steps < every else 0
    return done % every == 0 or done == steps or done == halfway


def build_objective(config: TrainConfig) -> Objective:
    """The objective of ``config.method`` with ``config.model`` (the model config's and the
    recipe's fields, flat) and the gradient checkpointing flag where the model config has a
    field for it."""
    objective_class = get_objective(config.method)
    objective = objective_class.from_saved(config.model)
    names = model_field_names(objective_class.config_class)
    flag_fields = [name for name in GRADIENT_CHECKPOINTING_FIELDS if name in names]
    if flag_fields:
        flagged = {**config.model, **{name: config.grad_checkpointing for name in flag_fields}}
        objective = objective_class.from_saved(flagged)
    elif config.grad_checkpointing:
        warnings.warn(f"{config.method}: the model config has no gradient checkpointing "
                      f"field; training without it", TrainingWarning, stacklevel=2)
    return objective


def build_optimizers(
    objective: Objective, modules: Mapping[str, nn.Module], config: TrainConfig
) -> tuple[dict[str, Optimizer], dict[str, LambdaLR]]:
    """One AdamW and one cosine schedule per optimizer group of the objective."""
    overrides = objective.optimizer_options()
    optimizers: dict[str, Optimizer] = {}
    schedulers: dict[str, LambdaLR] = {}
    for name, module_names in objective.optimizer_modules().items():
        parameters = [parameter for module_name in module_names
                      for parameter in modules[module_name].parameters()
                      if parameter.requires_grad]
        options: dict[str, Any] = {"lr": config.lr, "betas": config.betas,
                                   "weight_decay": config.weight_decay}
        extra = dict(overrides.get(name, {}))
        options["lr"] = extra.pop("lr", options["lr"]) * extra.pop("lr_scale", 1.0)
        options.update(extra)
        optimizers[name] = AdamW(parameters, **options)
        schedulers[name] = LambdaLR(optimizers[name], cosine_factor(config.steps))
    return optimizers, schedulers


def _check_resumable(config: TrainConfig, saved: TrainConfig, folder: Path) -> None:
    current, previous = config.to_dict(), saved.to_dict()
    differing = sorted(key for key in current
                       if key not in RESUME_IGNORED_FIELDS and current[key] != previous[key])
    if differing:
        details = ", ".join(f"{key}: {previous[key]!r} -> {current[key]!r}" for key in differing)
        raise FlatLandsDataError(folder, f"was trained with another config ({details}); use "
                                 "a new --out or the same settings to resume")


class JsonLog:
    """``log.jsonl`` of a run: appended by rank 0, cut back to the resumed step on resume."""

    def __init__(self, path: Path, enabled: bool, keep_until_step: int) -> None:
        self.path, self.enabled = path, enabled
        if not enabled:
            return
        kept: list[str] = []
        if keep_until_step > 0 and path.is_file():
            for line in path.read_text(encoding="utf-8").splitlines():
                try:
                    if json.loads(line).get("step", 0) <= keep_until_step:
                        kept.append(line)
                except json.JSONDecodeError:  # a line cut by a kill
                    continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("".join(line + "\n" for line in kept), encoding="utf-8")

    def write(self, record: Mapping[str, Any]) -> None:
        if self.enabled:
            with open(self.path, "a", encoding="utf-8") as stream:
                stream.write(json.dumps(record, allow_nan=True) + "\n")


@torch.no_grad()
def validate(
    objective: Objective, generator: nn.Module, batches: Iterator[Mapping[str, Tensor]],
    device: torch.device,
) -> float:
    """Validation micro-IoU (SPEC §5) at the training resolution.

    Predictions are thresholded at 0.5 and clamped with the pooled evidence
    (F_obs_r | (U_r & F_hat)); TP, FP, FN are summed over every batch on eval_mask_r and
    give one ratio, as :func:`flatlands.metrics.micro_iou` does for a single batch.

    Returns:
        sum TP / sum (TP + FP + FN); 1.0 when that is 0 / 0.
    """
    was_training = generator.training
    generator.eval()
    tp = fp = fn = 0
    try:
        for batch in batches:
            observed_floor = batch["observed_floor"].to(device)
            unobserved = batch["unobserved"].to(device)
            probability = objective.predict(generator, observed_floor, unobserved)
            completion = (observed_floor >= 0.5) | ((unobserved >= 0.5) & (probability >= 0.5))
            counts = confusion_counts(completion[:, 0].cpu(), batch["floor"][:, 0],
                                      batch["eval_mask"][:, 0])
            tp += int(counts["tp"].sum())
            fp += int(counts["fp"].sum())
            fn += int(counts["fn"].sum())
    finally:
        generator.train(was_training)
    union = tp + fp + fn
    return tp / union if union else 1.0


# --------------------------------------------------------------------------- the loop


def train(
    config: TrainConfig,
    data: str | os.PathLike[str] | Sequence[Any],
    out: str | os.PathLike[str],
    *,
    progress: bool = True,
    device: str | torch.device | None = None,
) -> dict[str, Any]:
    """Train ``config.method`` on the train split of ``data``; validate on its val split.

    Args:
        config: the training config.
        data: release folder or zip, packed store, or a sequence of observations (with
            splits); maps are read at 256 x 256 and pooled to ``config.resolution``.
        out: run folder (``last/``, ``best/``, ``log.jsonl``); if ``out/last`` holds a
            training state, training resumes from it (the config must match).
        progress: tqdm bar with loss and throughput (rank 0).
        device: ``None`` = CUDA (``LOCAL_RANK``) when available, else CPU.

    Under ``torchrun`` every rank calls this; rank 0 writes ``out`` and validates.

    Returns:
        summary: ``steps``, ``start_step``, ``best_step``, ``best_val_micro_iou``,
        ``val_micro_iou`` (last validation), ``seconds`` (wall time of this call),
        ``obs_per_s`` (over that wall time, validation and checkpoints included), ``out``.
    """
    context = distributed.setup(device)
    finished = False
    try:
        summary = _train(config, data, Path(out), progress, context)
        finished = True
    finally:
        distributed.cleanup(context, synchronize=finished)
    return summary


def _train(
    config: TrainConfig, data: Any, out: Path, progress: bool,
    context: distributed.DistributedContext,
) -> dict[str, Any]:
    device, main = context.device, context.is_main
    part = distributed.rank_slice(config.batch_size, context)
    configure_backends(device, config.deterministic)
    objective = build_objective(config)

    last, best = out / "last", out / "best"
    if main:
        recover_folder(last)
        recover_folder(best)
    distributed.barrier(context)
    resume = (last / TRAINING_STATE_FILE).is_file()
    if resume:
        saved = read_config(last)
        try:
            previous = TrainConfig.from_dict(saved["train"])
        except (KeyError, TypeError, ValueError) as error:
            raise FlatLandsDataError(last / CONFIG_FILE, f"no readable training settings: "
                                     f"{error}") from error
        _check_resumable(config, previous, out)
    elif main and best.exists():  # left by an attempt killed before its first last/
        shutil.rmtree(best)

    seed_everything(config.seed)
    modules = objective.build_modules()
    if "generator" not in modules:
        raise ValueError(f"{config.method}: build_modules() must return a 'generator'")
    for module in modules.values():
        module.to(device).train()
    optimizers, schedulers = build_optimizers(objective, modules, config)

    start_step, best_score, best_step = 0, -math.inf, None
    val_score: float | None = None
    if resume:
        state = load_training_state(last)
        load_module_state(modules, read_weights(last, saved.get(CHECKSUM_KEY)))
        for name, optimizer in optimizers.items():
            optimizer.load_state_dict(state["optimizers"][name])
        for name, scheduler in schedulers.items():
            scheduler.load_state_dict(state["schedulers"][name])
        start_step = int(state["step"])
        best_score = float(state.get("best_val_micro_iou", -math.inf))
        best_step = state.get("best_step")
        val_score = state.get("val_micro_iou")
        rng_states = state["rng"]
        if len(rng_states) == context.world_size:
            set_rng_state(rng_states[context.rank], device)
        else:  # resumed on another world size: the weights continue, the noise streams restart
            warnings.warn(f"resuming a {len(rng_states)}-process run on {context.world_size} "
                          f"processes: RNG streams are re-seeded", TrainingWarning,
                          stacklevel=2)
            seed_everything(_rank_seed(config.seed + start_step, context.rank))
    else:
        seed_everything(_rank_seed(config.seed, context.rank))
    wrapped = distributed.wrap_modules(
        modules, context, find_unused_parameters=objective.find_unused_parameters,
        sync_batchnorm=config.sync_batchnorm)
    generator = modules["generator"]

    train_set = open_split(data, "train")
    if len(train_set) == 0:
        raise FlatLandsDataError(str(data), "no observations in the train split")
    validation_on = main and config.val_every > 0
    val_set = open_split(data, "val") if validation_on else None
    if val_set is not None and len(val_set) == 0:
        warnings.warn(f"{data}: no val split: training without validation, so {best} is not "
                      f"written (the run's model is {last})", TrainingWarning, stacklevel=2)
        val_set, validation_on = None, False

    collate = PooledBatch(config.factor, config.conditioning)
    loader_options: dict[str, Any] = {
        "collate_fn": collate, "num_workers": config.num_workers,
        "pin_memory": device.type == "cuda",
    }
    order = GlobalBatchOrder(len(train_set), config.batch_size, config.seed)
    loader = DataLoader(
        ReportingDataset(train_set),
        batch_sampler=StepBatchSampler(order, start_step, config.steps, part),
        # its own generator: making the iterator must not draw from the global torch RNG
        generator=torch.Generator().manual_seed(config.seed), **loader_options,
    )

    def validation_batches() -> Iterator[Mapping[str, Tensor]]:
        assert val_set is not None
        indices = list(range(len(val_set)))
        batches = [indices[i:i + config.batch_size]
                   for i in range(0, len(indices), config.batch_size)]
        if config.val_batches is not None:
            batches = batches[:config.val_batches]
        return raise_bad_batches(DataLoader(
            ReportingDataset(val_set), batch_sampler=batches,
            generator=torch.Generator().manual_seed(0), **loader_options))

    def save(folder: Path, step: int, with_state: bool) -> None:
        extra = {"step": step, "val_micro_iou": val_score, "best_step": best_step,
                 "best_val_micro_iou": None if best_step is None else best_score}
        rng = distributed.gather_objects(rng_state(device), context) if with_state else None
        if not main:
            return
        training_state = None
        if with_state:
            training_state = {
                "step": step, "optimizers": {k: v.state_dict() for k, v in optimizers.items()},
                "schedulers": {k: v.state_dict() for k, v in schedulers.items()},
                "rng": rng, "best_val_micro_iou": best_score, "best_step": best_step,
                "val_micro_iou": val_score, "world_size": context.world_size,
            }
        save_model(folder, objective, modules, config.resolution, config, extra=extra,
                   training_state=training_state)

    log = JsonLog(out / LOG_FILE, main, start_step if resume else 0)
    if main:
        out.mkdir(parents=True, exist_ok=True)
    if resume and main:
        print(f"resuming from {last} at step {start_step} of {config.steps}", flush=True)
    bar = tqdm(total=config.steps, initial=start_step, disable=not (progress and main),
               desc=f"train {config.method}", unit="step", dynamic_ncols=True)
    started = time.perf_counter()
    window_start, window_steps = started, 0
    try:
        for step, batch in zip(range(start_step, config.steps), raise_bad_batches(loader),
                               strict=False):
            batch = {name: batch[name].to(device, non_blocking=True) for name in BATCH_MAPS}
            scalars = objective.training_step(wrapped, optimizers, batch, step)
            if "loss" not in scalars:
                raise KeyError(f"{config.method}.training_step must return a 'loss'")
            for scheduler in schedulers.values():
                scheduler.step()
            done, window_steps = step + 1, window_steps + 1
            bar.update(1)
            if done % config.log_every == 0 or done == config.steps:
                scalars = distributed.mean_over_ranks(scalars, context)
                now = time.perf_counter()
                rate = window_steps * config.batch_size / max(now - window_start, 1e-9)
                window_start, window_steps = now, 0
                lrs = {name: optimizer.param_groups[0]["lr"]
                       for name, optimizer in optimizers.items()}
                log.write({"step": done, **scalars, "lr": lrs, "obs_per_s": rate})
                bar.set_postfix(loss=f"{scalars['loss']:.4f}", obs_s=f"{rate:.1f}")
            if validation_on and (done % config.val_every == 0 or done == config.steps):
                paused = time.perf_counter()
                val_score = validate(objective, generator, validation_batches(), device)
                improved = val_score > best_score
                if improved:
                    best_score, best_step = val_score, done
                log.write({"step": done, "val_micro_iou": val_score,
                           "best_val_micro_iou": best_score, "best_step": best_step})
                if improved:
                    save(best, done, with_state=False)
                window_start += time.perf_counter() - paused  # throughput counts training only
            if checkpoint_due(done, config.steps, config.checkpoint_every):
                paused = time.perf_counter()
                save(last, done, with_state=True)
                window_start += time.perf_counter() - paused
    finally:
        bar.close()
    seconds = time.perf_counter() - started
    trained = config.steps - start_step
    return {
        "steps": config.steps, "start_step": start_step, "best_step": best_step,
        "best_val_micro_iou": None if best_step is None else best_score,
        "val_micro_iou": val_score, "seconds": seconds,
        "obs_per_s": trained * config.batch_size / seconds if trained and seconds else 0.0,
        "out": str(out),
    }
