"""Arguments shared by the data-reading subcommands."""

from __future__ import annotations

import argparse
import importlib
import math
from types import ModuleType
from typing import Any

from flatlands.errors import FlatLandsDataError
from flatlands.inference import RUNTIMES, SOLVERS
from flatlands.io.release import DEFAULT_OOD_SOURCES
from flatlands.observation import CONDITIONINGS
from flatlands.training.config import MAX_SEED

REPORT_EXTRA: tuple[str, ...] = ("matplotlib", "markdown")
"""Packages of the ``report`` extra."""


class NumberRule:
    """An ``argparse`` type: parses a number and enforces a lower bound, so a bad value
    ends in argparse's usage message and exit 2 (``argument --every: must be an integer
    >= 1, got '0'``), never in a traceback deep inside a run.

    Attributes:
        kind: ``int`` or ``float``.
        minimum: the smallest value allowed (None: any finite value).
        bad_values: values outside the rule, for the test that feeds every option them.
    """

    def __init__(self, kind: type, minimum: float | None = None, strict: bool = False,
                 maximum: int | None = None) -> None:
        self.kind, self.minimum, self.strict, self.maximum = kind, minimum, strict, maximum
        noun = "an integer" if kind is int else "a number"
        relation = ">" if strict else ">="
        self.rule = noun if minimum is None else f"{noun} {relation} {minimum:g}"
        if maximum is not None:
            self.rule += f" and <= {maximum}"
        self.__name__ = self.rule  # argparse names the type in some messages
        below = [] if minimum is None else [f"{minimum - 1:g}"]
        if minimum is not None and (strict or (minimum > 0 and kind is int)):
            below.append("0" if kind is int else f"{minimum:g}")
        above = [] if maximum is None else [str(maximum + 1)]
        self.bad_values: tuple[str, ...] = (*below, *above, "ten",
                                            "1.5" if kind is int else "nan")

    def __call__(self, text: str) -> int | float:
        try:
            value = self.kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {self.rule}, got {text!r}") from None
        low = self.minimum is not None and (value <= self.minimum if self.strict
                                            else value < self.minimum)
        high = self.maximum is not None and value > self.maximum
        if not math.isfinite(value) or low or high:
            raise argparse.ArgumentTypeError(f"must be {self.rule}, got {text!r}")
        return value


POSITIVE_INT = NumberRule(int, 1)
"""Counts that must be at least 1 (``--batch-size``, ``--samples``, ``--every``, ...)."""

AT_LEAST_TWO = NumberRule(int, 2)
"""Counts of things compared with each other (observations per multi-solution case, the
candidate pool)."""

COUNT = NumberRule(int, 0)
"""Counts where 0 means none or never (``--limit``, ``--workers``, ``--gallery``, ...)."""

SEED = NumberRule(int, 0, maximum=MAX_SEED)
"""Seeds: non-negative (NumPy's ``SeedSequence``) and within a signed 64-bit integer
(``torch.manual_seed``)."""

NON_NEGATIVE_REAL = NumberRule(float, 0)
"""Finite reals >= 0 (guidance scales)."""

POSITIVE_REAL = NumberRule(float, 0, strict=True)
"""Finite reals > 0 (scales, ratios, lengths, learning rates)."""

REAL = NumberRule(float)
"""Any finite real (intrinsics, whose own rules the front end checks)."""


def device(text: str) -> str:
    """An ``argparse`` type for ``--device``: a torch device this machine has (``cpu``,
    ``cuda``, ``cuda:1``, ``mps``); a bad name or a missing device ends in argparse's usage
    message and exit 2, before any model loads."""
    import torch

    try:
        parsed = torch.device(text)
    except RuntimeError:
        raise argparse.ArgumentTypeError(f"must be a torch device (cpu, cuda, cuda:1, mps), "
                                         f"got {text!r}") from None
    if parsed.type == "cuda":
        if not torch.cuda.is_available():
            raise argparse.ArgumentTypeError(f"{text!r}: this torch sees no CUDA device")
        if parsed.index is not None and parsed.index >= torch.cuda.device_count():
            raise argparse.ArgumentTypeError(f"{text!r}: this machine has "
                                             f"{torch.cuda.device_count()} CUDA devices")
    elif parsed.type == "mps" and not torch.backends.mps.is_available():
        raise argparse.ArgumentTypeError(f"{text!r}: this torch sees no MPS device")
    elif parsed.type not in ("cpu", "cuda", "mps"):
        raise argparse.ArgumentTypeError(f"{text!r}: only cpu, cuda and mps are supported")
    return text


def add_data_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --data, --split, --limit, --batch-size, --ood-source and --skip-invalid."""
    parser.add_argument("--data", required=True,
                        help="release folder, release .zip, or packed store (flatlands pack)")
    parser.add_argument("--split", default="test",
                        help="split to use: train, val, test, or 'all' (default: test)")
    parser.add_argument("--limit", type=COUNT, default=None, help="only the first N observations")
    parser.add_argument("--every", type=POSITIVE_INT, default=1, metavar="K",
                        help="only every K-th observation: an evenly spread subset (default: 1)")
    parser.add_argument("--batch-size", type=POSITIVE_INT, default=16,
                        help="observations per batch (default: 16)")
    parser.add_argument("--ood-source", action="append", default=None, metavar="NAME",
                        help="source marked OOD, besides those the data declares (flatlands "
                        "build --ood-source records them; repeatable; default: "
                        f"{', '.join(DEFAULT_OOD_SOURCES)} unless the data says otherwise)")
    parser.add_argument("--skip-invalid", action="store_true",
                        help="skip and count invalid observations instead of stopping")


def add_method_arguments(parser: argparse.ArgumentParser, required: bool,
                         sweep: bool = False, method_help: str | None = None,
                         samples_default: int | None = 1, samples_help: str | None = None
                         ) -> None:
    """``--method``, ``--checkpoint``, ``--samples``, ``--seed``, and the sampler options
    ``--steps`` / ``--guidance`` (several values each when ``sweep``) and ``--temperature``."""
    parser.add_argument("--method", required=required,
                        help=method_help or "registered method (flatlands methods)")
    parser.add_argument("--checkpoint", default=None,
                        help="model folder, training run or shipped model id of a learned "
                        "method (default: the shipped model for the conditioning, "
                        "flatlands models)")
    parser.add_argument("--samples", "-K", type=POSITIVE_INT, default=samples_default,
                        help=samples_help or "samples K per observation (default: 1)")
    parser.add_argument("--seed", type=SEED, default=0, help="run seed (default: 0)")
    many = {"nargs": "+"} if sweep else {}
    suffix = " (several values: one evaluation each and OUT/sweep.md)" if sweep else ""
    parser.add_argument("--steps", type=POSITIVE_INT, default=None, metavar="N", **many,
                        help="sampler steps of diffusion / flow_matching / fm_xattn / fm_residual "
                        "/ fm_residual_distilled (default: 50, 50, 25, 5, 2)" + suffix)
    parser.add_argument("--guidance", type=NON_NEGATIVE_REAL, default=None, metavar="S", **many,
                        help="classifier-free guidance scale s (default: 2; fm_residual: 0)"
                        + suffix)
    parser.add_argument("--temperature", type=NON_NEGATIVE_REAL, default=None, metavar="T",
                        help="samplers: factor on the initial noise (default 1, the learned "
                        "posterior; below 1 samples nearer the mode, 0 one deterministic "
                        "sample)")
    parser.add_argument("--solver", choices=SOLVERS, default=None,
                        help="samplers: the ODE solver of flow_matching / fm_xattn / "
                        "fm_residual, heun (default, 2 network evaluations per step) or euler "
                        "(1); diffusion has ddim only")
    add_runtime_argument(parser)


def add_runtime_argument(parser: argparse.ArgumentParser) -> None:
    """``--runtime {torch,onnx}``: where a learned method's network runs."""
    parser.add_argument("--runtime", choices=RUNTIMES, default=None,
                        help="network runtime of a learned method: torch (default) or onnx "
                        "(exported once to ~/.cache/flatlands/onnx, or $FLATLANDS_CACHE/onnx, "
                        "and run by ONNX Runtime on the CPU; the onnx extra); no effect on "
                        "the naive methods")


def add_conditioning_argument(parser: argparse.ArgumentParser, default: str | None = "paper"
                              ) -> None:
    """``--conditioning {paper,open}``: what a model is told is unobserved."""
    parser.add_argument("--conditioning", choices=CONDITIONINGS, default=default,
                        help="what the model is told is unobserved: 'paper' U = V & ~O (the "
                        "benchmark's), 'open' ~O on the whole canvas (what a robot's front end "
                        "gives); scores stay on U & V (default: paper)")


def split_value(split: str) -> str | None:
    """``all`` means every split."""
    return None if split == "all" else split



def report_module(name: str) -> ModuleType:
    """Import a module that needs the ``report`` extra; a missing matplotlib or markdown
    becomes a :class:`FlatLandsDataError` that says how to install it."""
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as error:
        if (error.name or "").split(".")[0] not in REPORT_EXTRA:
            raise
        raise FlatLandsDataError(error.name, "not installed: pip install 'flatlands[report]'"
                                 ) from error


def add_outlier_argument(parser: argparse.ArgumentParser) -> None:
    """``--outlier-std-ratio R`` and ``--outlier-rule`` of the front end's statistical
    outlier removal."""
    parser.add_argument("--outlier-std-ratio", type=POSITIVE_REAL, default=None, metavar="R",
                        help="front end: drop floor points whose mean neighbour distance exceeds "
                        "the mean by R standard deviations (default: 1.5, the paper's; larger "
                        "keeps more of the sparse far floor)")
    parser.add_argument("--outlier-rule", choices=("paper", "depth"), default=None,
                        help="front end: 'paper' compares mean neighbour distances as they "
                        "are (the default), 'depth' divides them by the point's depth first, "
                        "so the sparse far floor is not taken for outliers")


def frontend_config(args: argparse.Namespace, **settings: Any) -> Any:
    """The front end's :class:`~flatlands.frontend.pipeline.FrontEndConfig` from ``settings``
    and ``--outlier-std-ratio``; a bad value is refused naming the flag."""
    from flatlands.workflows.complete import front_end_config

    return front_end_config(getattr(args, "outlier_std_ratio", None),
                            getattr(args, "outlier_rule", None), **settings)
