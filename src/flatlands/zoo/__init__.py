"""The model zoo: trained models that ship inside the package.

Each shipped model is an ordinary model folder (``config.json`` + ``model.safetensors``,
:mod:`flatlands.inference.model_folder`; a LaMa ensemble is a folder of ``member_<seed>``
model folders) under ``flatlands/zoo/models/<id>/``, listed in ``models/index.json`` with
what the model card (``docs/models.md``) says of it: method, conditioning, working
resolution, parameters, training data and steps, the command that rebuilds it, and its
scores (each recomputed by ``flatlands evaluate`` from the recorded command).

A learned method given no checkpoint uses the default shipped model of its method for the
conditioning in use (:func:`default_model`). :func:`ship_model` turns a training run into
a shipped folder (weights in fp16 unless asked otherwise, training-only modules dropped).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from safetensors.torch import save_file

from flatlands.errors import FlatLandsDataError
from flatlands.files import atomic_write_json, json_text, read_json, write_folder_atomic
from flatlands.inference.model_folder import (
    CHECKSUM_KEY,
    CONFIG_FILE,
    FORMAT,
    WEIGHTS_FILE,
    load_model,
    module_state,
    read_config,
    resolve_model_folder,
    sha256_of,
)
from flatlands.observation import CONDITIONINGS

ZOO_DIR = Path(__file__).resolve().parent / "models"
"""Where the shipped model folders live (package data)."""

INDEX_FILE = "index.json"
"""The list of shipped models, in :data:`ZOO_DIR`."""

ENSEMBLE_MEMBER_PREFIX = "member_"
"""A shipped ensemble holds one model folder per member, ``member_<seed>``."""


@dataclass(frozen=True)
class ShippedModel:
    """One entry of the zoo's index.

    Attributes:
        id: folder name under :data:`ZOO_DIR` (e.g. ``unet-open-128``).
        method: registered method name.
        conditioning: the conditioning it was trained for (``paper`` or ``open``).
        resolution: working side r (cells; the 256 x 256 map is pooled to r x r).
        parameters: trainable parameters of the network(s) that infer.
        dtype: stored weight type (``float16`` or ``float32``).
        data: the training data, in words.
        steps: optimisation steps.
        train_minutes: wall time of the training, minutes (None: not recorded).
        rebuild: the commands that rebuild the data and retrain it.
        scores: data set name -> metric -> value, as ``flatlands evaluate`` reported it.
        default: the model a learned method uses with no checkpoint for this conditioning.
    """

    id: str
    method: str
    conditioning: str
    resolution: int
    parameters: int
    dtype: str
    data: str
    steps: int
    train_minutes: float | None = None
    rebuild: tuple[str, ...] = ()
    scores: dict[str, dict[str, float]] = field(default_factory=dict)
    default: bool = True

    @property
    def folder(self) -> Path:
        return ZOO_DIR / self.id

    def to_dict(self) -> dict[str, Any]:
        values = asdict(self)
        values["rebuild"] = list(self.rebuild)
        return values

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], where: Path) -> ShippedModel:
        try:
            entry = cls(**{**values, "rebuild": tuple(values.get("rebuild", ()))})
        except TypeError as error:
            raise FlatLandsDataError(where, f"bad model entry {values.get('id')!r}: {error}"
                                     ) from error
        if entry.conditioning not in CONDITIONINGS:
            raise FlatLandsDataError(where, f"model {entry.id!r}: unknown conditioning "
                                     f"{entry.conditioning!r}")
        return entry


def shipped_models(zoo: Path | None = None) -> list[ShippedModel]:
    """Every model of the index, in its order (an empty list when there is no index).

    Raises:
        FlatLandsDataError: the index is damaged, two entries share an id, or two are the
            default of one method and conditioning.
    """
    folder = ZOO_DIR if zoo is None else Path(zoo)
    path = folder / INDEX_FILE
    if not path.is_file():
        return []
    values = read_json(path)
    if not isinstance(values, dict) or not isinstance(values.get("models"), list):
        raise FlatLandsDataError(path, "must hold {\"models\": [...]}")
    models = [ShippedModel.from_dict(item, path) for item in values["models"]]
    ids = [model.id for model in models]
    defaults = [(m.method, m.conditioning) for m in models if m.default]
    if len(set(ids)) != len(ids) or len(set(defaults)) != len(defaults):
        raise FlatLandsDataError(path, "model ids and the default of each method and "
                                 "conditioning must be unique")
    return models


def frame_default(zoo: Path | None = None) -> ShippedModel | None:
    """The model ``flatlands complete`` and ``flatlands demo`` use with no ``--method``: the
    index's ``frame_default`` (the best shipped open-conditioning sampler, chosen when it
    was shipped), else the first open-conditioning default, else None."""
    folder = ZOO_DIR if zoo is None else Path(zoo)
    models = shipped_models(folder)
    chosen = _index(folder).get("frame_default")
    for model in models:
        if model.id == chosen:
            return model
    return next((m for m in models if m.conditioning == "open" and m.default), None)


def fusion_model(method: str, zoo: Path | None = None) -> ShippedModel | None:
    """The variant of ``method`` that fused maps (``flatlands fuse``, ``e2e --trajectory``)
    use with no checkpoint: the index's ``fusion_default`` for it (e.g. one trained on
    multi-view evidence, chosen when it was shipped); None where the index names none, and
    the method's default for the open conditioning serves."""
    folder = ZOO_DIR if zoo is None else Path(zoo)
    chosen = _index(folder).get("fusion_default", {}).get(method)
    return next((model for model in shipped_models(folder)
                 if model.id == chosen and model.method == method), None)


def _index(folder: Path) -> dict[str, Any]:
    path = folder / INDEX_FILE
    return read_json(path) if path.is_file() else {"models": []}


def default_model(method: str, conditioning: str = "paper", zoo: Path | None = None
                  ) -> ShippedModel | None:
    """The default shipped model of ``method`` for ``conditioning`` (None: none ships)."""
    for model in shipped_models(zoo):
        if model.method == method and model.conditioning == conditioning and model.default:
            return model
    return None


def folder_or_shipped(value: str, zoo: Path | None = None) -> str:
    """``value`` as given when it is a path that exists, else the folder of the shipped
    model of that id, else ``value`` (for the loader to name as missing)."""
    if Path(value).exists() or value not in {model.id for model in shipped_models(zoo)}:
        return value
    return str(model_by_id(value, zoo).folder)


def model_by_id(model_id: str, zoo: Path | None = None) -> ShippedModel:
    """The shipped model ``model_id``.

    Raises:
        FlatLandsDataError: no such id (the message lists the shipped ones).
    """
    models = shipped_models(zoo)
    for model in models:
        if model.id == model_id:
            return model
    known = ", ".join(model.id for model in models) or "none"
    raise FlatLandsDataError(f"zoo:{model_id}", f"no such shipped model (shipped: {known})")


def _inference_files(source: Path, fp16: bool) -> tuple[dict[str, Any], int]:
    """The files (name -> writer) of an inference-only copy of the model folder
    ``source``, and its parameter count."""
    loaded = load_model(source)
    state = module_state(loaded.modules)
    if fp16:
        state = {key: value.half() if value.is_floating_point() else value
                 for key, value in state.items()}
    config = {key: value for key, value in read_config(source).items() if key != CHECKSUM_KEY}
    config.update(format=FORMAT, dtype="float16" if fp16 else "float32")

    def write_config(path: Path) -> None:  # after the weights: it records their checksum
        checksum = {CHECKSUM_KEY: sha256_of(path.parent / WEIGHTS_FILE)}
        path.write_text(json_text({**config, **checksum}), encoding="utf-8")

    files = {WEIGHTS_FILE: lambda path: save_file(state, str(path), metadata={"format": FORMAT}),
             CONFIG_FILE: write_config}
    parameters = sum(parameter.numel() for module in loaded.modules.values()
                     for parameter in module.parameters())
    return files, parameters


def _subfolder(files: Mapping[str, Any]) -> Any:
    """A writer that makes a folder holding ``files`` (name -> writer)."""
    def write(path: Path) -> None:
        path.mkdir()
        for name, writer in files.items():
            writer(path / name)
    return write


def ship_model(run: str | Path | None, entry: ShippedModel, *, fp16: bool = True,
               zoo: Path | None = None, members: Sequence[str | Path] = (),
               frame_default: bool = False, fusion_default: bool = False) -> ShippedModel:
    """Write ``run``'s inference model into the zoo as ``entry.id`` and add it to the index.

    The folder holds only what inference loads (the sampling network; no discriminator, no
    online weights of an EMA run, no training state). A LaMa ensemble gives its
    ``members`` (model folders or runs) instead of ``run``, shipped as ``member_<i>``.
    ``frame_default`` makes it the model of ``complete`` and ``demo`` without ``--method``;
    ``fusion_default`` the model of its method on fused maps (:func:`fusion_model`).

    Returns:
        ``entry`` with ``parameters``, ``resolution`` and ``dtype`` taken from the model.
    """
    folder = ZOO_DIR if zoo is None else Path(zoo)
    sources = [resolve_model_folder(path) for path in (members or [run])]
    parameters = 0
    files: dict[str, Any] = {}
    for index, source in enumerate(sources):
        inner, count = _inference_files(source, fp16)
        parameters += count
        if members:
            files[f"{ENSEMBLE_MEMBER_PREFIX}{index}"] = _subfolder(inner)
        else:
            files.update(inner)
    write_folder_atomic(folder / entry.id, files)
    shipped = replace(entry, parameters=parameters,
                      resolution=int(read_config(sources[0])["resolution"]),
                      dtype="float16" if fp16 else "float32")
    models = [model for model in shipped_models(folder) if model.id != entry.id]
    if shipped.default:  # one default per method and conditioning
        models = [replace(model, default=False)
                  if (model.method, model.conditioning) == (shipped.method, shipped.conditioning)
                  else model for model in models]
    index = {key: value for key, value in _index(folder).items() if key != "models"}
    if frame_default:
        index["frame_default"] = shipped.id
    if fusion_default:
        index["fusion_default"] = {**index.get("fusion_default", {}), shipped.method: shipped.id}
    atomic_write_json(folder / INDEX_FILE,
                      {**index, "models": [model.to_dict() for model in [*models, shipped]]})
    return shipped


def weights_megabytes(zoo: Path | None = None) -> float:
    """Total size of the shipped weight files, MB (10^6 bytes)."""
    folder = ZOO_DIR if zoo is None else Path(zoo)
    return sum(path.stat().st_size for path in folder.rglob(WEIGHTS_FILE)) / 1e6


def describe(model: ShippedModel) -> str:
    """One line for ``flatlands models``: the facts, then each score's IoU (and
    All-Floor's on the same observations)."""
    scores = "; ".join(
        f"{name} IoU {values['iou']:.3f}" + (f" (All-Floor {values['all_floor_iou']:.3f})"
                                             if "all_floor_iou" in values else "")
        for name, values in model.scores.items() if "iou" in values)
    minutes = "" if model.train_minutes is None else f", {model.train_minutes:.0f} min"
    return (f"{model.id}: {model.method}, {model.conditioning} conditioning, "
            f"{model.resolution} x {model.resolution}, {model.parameters / 1e6:.2f} M "
            f"parameters ({model.dtype}), {model.steps} steps{minutes}"
            + (f" | {scores}" if scores else "") + (" [default]" if model.default else ""))


CARD_BEGIN = "<!-- models: generated by `flatlands models card`; do not edit by hand -->"
CARD_END = "<!-- end of models -->"
"""The lines that enclose the generated part of ``docs/models.md``."""


def render_card(models: Sequence[ShippedModel]) -> str:
    """The generated part of the model card: one section per shipped model with its facts,
    the commands that rebuild it and its scores (Markdown, between :data:`CARD_BEGIN`
    and :data:`CARD_END`); the default column says ``fuse`` for a method's variant for fused
    maps (:func:`fusion_model`)."""
    lines = [CARD_BEGIN, ""]
    if not models:
        lines += ["No model ships yet.", ""]
    for model in models:
        minutes = "–" if model.train_minutes is None else f"{model.train_minutes:.0f} min"
        fused = getattr(fusion_model(model.method), "id", None) == model.id
        default = "yes" if model.default else "fuse" if fused else "no"
        lines += [f"### `{model.id}`", "",
                  "| method | conditioning | resolution | parameters | weights | steps | "
                  "train time | default |",
                  "|---|---|---|---|---|---|---|---|",
                  f"| `{model.method}` | {model.conditioning} | {model.resolution} x "
                  f"{model.resolution} | {model.parameters / 1e6:.2f} M | {model.dtype} | "
                  f"{model.steps} | {minutes} | {default} |", "",
                  f"Training data: {model.data}", ""]
        if model.rebuild:
            lines += ["Rebuild:", "", "```bash", *model.rebuild, "```", ""]
        if model.scores:
            metrics = sorted({key for values in model.scores.values() for key in values
                              if key != "n"})
            lines += ["| scored on | N | " + " | ".join(metrics) + " |",
                      "|---|---|" + "---|" * len(metrics)]
            for name, values in model.scores.items():
                cells = [f"{values[key]:.3f}" if key in values else "–" for key in metrics]
                lines.append(f"| {name} | {int(values.get('n', 0))} | " + " | ".join(cells)
                             + " |")
            lines.append("")
    lines.append(CARD_END)
    return "\n".join(lines)

__all__ = [
    "CARD_BEGIN",
    "CARD_END",
    "INDEX_FILE",
    "ZOO_DIR",
    "ShippedModel",
    "default_model",
    "describe",
    "folder_or_shipped",
    "frame_default",
    "fusion_model",
    "model_by_id",
    "render_card",
    "ship_model",
    "shipped_models",
    "weights_megabytes",
]

