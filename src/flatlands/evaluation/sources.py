"""Where the K samples of each observation come from: a registered method or a
predictions folder. The evaluator treats both alike."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flatlands.errors import FlatLandsDataError
from flatlands.evaluation.scoring import method_probability
from flatlands.methods import (
    CompletionMethod,
    create_method,
    method_classes,
    observation_seed,
)
from flatlands.methods.registry import shipped_checkpoint
from flatlands.observation import CONDITIONINGS, Observation, model_unobserved
from flatlands.predictions import read_info, read_prediction


def conditioning_label(conditioning: str) -> str:
    """Row-label suffix of a conditioning: empty for the paper's, `` [open]`` otherwise."""
    return "" if conditioning == "paper" else f" [{conditioning}]"


def resolved_checkpoint(checkpoint: str | None) -> str | None:
    """A checkpoint as ``run.json`` records it: an existing folder as its absolute path (so
    ``runs/x`` and ``/work/runs/x`` are one run), anything else (a shipped id) as given."""
    if checkpoint is None or not Path(checkpoint).exists():
        return checkpoint
    return str(Path(checkpoint).resolve())


class MethodSamples:
    """Samples drawn from a completion method, seeded per observation id.

    Args:
        method: the completion method.
        samples: K.
        seed: run seed; observation ``i`` uses ``observation_seed(seed, obs_id)``, so its
            samples do not depend on batch size, order or resumption.
        checkpoint: the model folder or run it was loaded from (names the row).
        conditioning: what the method is told is unobserved (:data:`CONDITIONINGS`):
            ``paper`` U, ``open`` ~O on the whole canvas; scoring stays on U & V.
    """

    def __init__(self, method: CompletionMethod, samples: int, seed: int,
                 checkpoint: str | None = None, conditioning: str = "paper") -> None:
        if conditioning not in CONDITIONINGS:
            raise ValueError(f"unknown conditioning {conditioning!r}; one of "
                             f"{', '.join(CONDITIONINGS)}")
        self.method, self.samples, self.seed, self.checkpoint = method, samples, seed, checkpoint
        self.conditioning = conditioning
        # A checkpoint names the row, so two runs of one method stay apart in comparisons.
        self.label = method.name if checkpoint is None else (
            f"{method.name} ({Path(checkpoint).name})")
        self.label += method.settings_label() + conditioning_label(conditioning)

    def describe(self) -> dict[str, Any]:
        """The settings that determine the samples (recorded in ``run.json``; a checkpoint
        folder as its absolute path; the conditioning only when it is not the paper's, so
        earlier run files still match)."""
        described = {"method": self.method.name,
                     "checkpoint": resolved_checkpoint(self.checkpoint),
                     "samples": self.samples, "seed": self.seed, **self.method.settings()}
        if self.conditioning != "paper":
            described["conditioning"] = self.conditioning
        return described

    def __call__(self, observations: Sequence[Observation]) -> np.ndarray:
        """bool ``(N, K, H, W)`` completions, clamped to the evidence the method was given."""
        return self.samples_and_probability(observations)[0]

    def samples_and_probability(self, observations: Sequence[Observation]
                                ) -> tuple[np.ndarray, np.ndarray]:
        """The completions and the floor probability they carry, float32 ``(N, H, W)``
        (:meth:`~flatlands.methods.CompletionMethod.complete_with_probability`)."""
        observed_floor = np.stack([obs.observed_floor for obs in observations])
        unobserved = model_unobserved(np.stack([obs.unobserved for obs in observations]),
                                      np.stack([obs.valid for obs in observations]),
                                      self.conditioning)
        seeds = [observation_seed(self.seed, obs.obs_id) for obs in observations]
        if not hasattr(self.method, "complete_with_probability"):  # a duck-typed method
            samples = self.method.complete(observed_floor, unobserved, self.samples, seeds)
            return samples, method_probability(samples, None)
        return self.method.complete_with_probability(observed_floor, unobserved, self.samples,
                                                     seeds)


class PredictionSamples:
    """Samples read from a ``flatlands predict`` folder (or any folder of the same format).

    Every observation must have the same K; the first file read fixes it. The conditioning
    is the one ``predictions.json`` records (``paper`` when it says none); a different
    ``conditioning`` given by the caller is refused.
    """

    def __init__(self, folder: str | Path, label: str | None = None,
                 conditioning: str | None = None) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FlatLandsDataError(self.folder, "predictions folder does not exist")
        self.info = read_info(self.folder)
        recorded = self.info.get("conditioning", "paper")
        if conditioning is not None and conditioning != recorded:
            raise FlatLandsDataError(self.folder / "predictions.json",
                                     f"written under the {recorded} conditioning, not "
                                     f"--conditioning {conditioning}")
        self.conditioning = recorded
        self.label = (label or self.info.get("method") or self.folder.name) + \
            conditioning_label(recorded)
        self.samples: int | None = self.info.get("samples")

    def describe(self) -> dict[str, Any]:
        described = {"predictions": str(self.folder.resolve()), "method": self.label,
                     "samples": self.samples}
        if self.conditioning != "paper":
            described["conditioning"] = self.conditioning
        return described

    def unmatched(self, obs_ids: Iterable[str]) -> list[str]:
        """Names of the folder's prediction files (``<obs_id>.npz``) whose id is not in
        ``obs_ids``, sorted; hidden files (e.g. temporary ones) are not counted."""
        known = set(obs_ids)
        return sorted(path.name for path in self.folder.glob("*.npz")
                      if not path.name.startswith(".") and path.stem not in known)

    def __call__(self, observations: Sequence[Observation]) -> np.ndarray:
        batch = [read_prediction(self.folder, obs, self.conditioning) for obs in observations]
        for obs, samples in zip(observations, batch, strict=True):
            if self.samples is None:
                self.samples = samples.shape[0]
            if samples.shape[0] != self.samples:
                raise FlatLandsDataError(
                    f"{self.folder / (obs.obs_id + '.npz')} (observation {obs.obs_id})",
                    f"has {samples.shape[0]} samples, expected K = {self.samples} like the others",
                )
        return np.stack(batch)


SAMPLER_OPTIONS: tuple[str, ...] = ("steps", "guidance", "temperature", "solver")


def check_sampler_options(name: str, options: dict[str, Any]) -> None:
    """Raise ``ValueError`` when sampler options are given to a method without a sampler."""
    cls = method_classes().get(name)
    if cls is None:
        return  # create_method reports the unknown name
    unknown = [key for key in SAMPLER_OPTIONS
               if options.get(key) is not None and key not in cls.sampler_options]
    if unknown:
        raise ValueError(f"method {name!r} has no sampler: it takes no "
                         f"{', '.join('--' + key for key in unknown)}")


def method_source(name: str, checkpoint: str | None, samples: int, seed: int,
                  conditioning: str = "paper", **options: Any) -> MethodSamples:
    """Build the sample source of a registered method under ``conditioning``.

    A learned method with no ``checkpoint`` uses the default shipped model for the
    conditioning (the row is named by its id). ``options`` whose value is None are
    dropped; sampler options (``steps``, ``guidance``, ``temperature``, ``solver``) given to a
    method
    without a sampler raise ``ValueError``; ``runtime`` is dropped for a method without a
    network.
    """
    options = {key: value for key, value in options.items() if value is not None}
    check_sampler_options(name, options)
    cls = method_classes().get(name)
    if cls is not None and not cls.needs_checkpoint:
        options.pop("runtime", None)
    if checkpoint is None and cls is not None and cls.needs_checkpoint:
        checkpoint = str(shipped_checkpoint(name, conditioning))  # names the row: the model id
    try:
        method = create_method(name, checkpoint, conditioning=conditioning, **options)
    except KeyError as error:  # an unknown name: the message lists the registered ones
        raise FlatLandsDataError("--method", str(error.args[0] if error.args else error)
                                 ) from error
    if checkpoint is not None:
        trained = trained_conditioning(checkpoint)
        if trained is not None and trained != conditioning:
            print(f"note: {checkpoint} was trained for the {trained} conditioning and is scored "
                  f"in the {conditioning} conditioning (--conditioning {trained} matches its "
                  "training)", file=sys.stderr)
    return MethodSamples(method, samples, seed, checkpoint=checkpoint,
                         conditioning=conditioning)


def trained_conditioning(checkpoint: str) -> str | None:
    """The conditioning the model folder, run or shipped id ``checkpoint`` was trained for
    (``config.json``'s ``train.conditioning``; ``paper`` for runs from before the option),
    or None when its config does not say (a model assembled from others)."""
    from flatlands.inference.model_folder import read_config
    from flatlands.zoo import folder_or_shipped

    try:
        train = read_config(folder_or_shipped(checkpoint)).get("train")
    except FlatLandsDataError:
        return None
    if not isinstance(train, dict):
        return None
    return str(train.get("conditioning", "paper"))
