"""Registry of completion methods by name (``flatlands methods`` lists it)."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from flatlands.methods.base import CompletionMethod
from flatlands.zoo import default_model, folder_or_shipped, shipped_models

_REGISTRY: dict[str, type[CompletionMethod]] = {}

_BUILTIN_MODULES: tuple[str, ...] = (
    "flatlands.methods.naive",
    "flatlands.methods.learned",
    "flatlands.methods.lama_ensemble",
    "flatlands.methods.samplers",
)
"""Modules whose import registers the built-in methods."""


def register_method(cls: type[CompletionMethod]) -> type[CompletionMethod]:
    """Class decorator: register ``cls`` under ``cls.name``."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    if cls.name in _REGISTRY and _REGISTRY[cls.name] is not cls:
        raise ValueError(f"method name {cls.name!r} registered twice")
    _REGISTRY[cls.name] = cls
    return cls


def _load_builtins() -> None:
    for module in _BUILTIN_MODULES:
        importlib.import_module(module)


def method_classes() -> dict[str, type[CompletionMethod]]:
    """All registered methods, name -> class: the built-in ones in :data:`_BUILTIN_MODULES`
    order (whatever was imported first), then any others in registration order."""
    _load_builtins()

    def rank(item: tuple[str, type[CompletionMethod]]) -> int:
        module = item[1].__module__
        return _BUILTIN_MODULES.index(module) if module in _BUILTIN_MODULES else len(
            _BUILTIN_MODULES)

    return dict(sorted(_REGISTRY.items(), key=rank))


def create_method(
    name: str, checkpoint: str | Path | None = None, *, conditioning: str = "paper",
    **options: Any
) -> CompletionMethod:
    """Build the method ``name``; learned methods load weights from ``checkpoint`` (a model
    folder, a training run or a shipped model id, :func:`flatlands.zoo.folder_or_shipped`),
    or with none from the default shipped model of the method for ``conditioning``
    (:func:`flatlands.zoo.default_model`).

    Raises:
        KeyError: unknown name (the message lists the registered ones).
        ValueError: a checkpoint is needed and none is given or shipped, or one is given to
            a method without one.
    """
    classes = method_classes()
    if name not in classes:
        raise KeyError(f"unknown method {name!r}; registered: {', '.join(classes)}")
    cls = classes[name]
    if cls.needs_checkpoint:
        if checkpoint is None:
            checkpoint = shipped_checkpoint(name, conditioning)
        checkpoint = folder_or_shipped(str(checkpoint))
        return cls.from_checkpoint(Path(checkpoint), **options)  # type: ignore[attr-defined]
    if checkpoint is not None:
        raise ValueError(f"method {name!r} takes no checkpoint")
    return cls(**options)


def shipped_checkpoint(name: str, conditioning: str = "paper") -> Path:
    """The folder of the default shipped model of ``name`` for ``conditioning``.

    Raises:
        ValueError: none ships (the message says what does).
    """
    model = default_model(name, conditioning)
    if model is not None:
        return model.folder
    others = [f"{m.id} ({m.conditioning})" for m in shipped_models() if m.method == name]
    hint = f"; shipped for it: {', '.join(others)}" if others else ""
    raise ValueError(f"method {name!r} needs --checkpoint: no shipped model for the "
                     f"{conditioning} conditioning (flatlands models lists them){hint}")
