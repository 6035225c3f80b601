"""A model family's inference rule, and the registry that rebuilds a saved model by name.

A :class:`ModelFamily` knows what inference needs of a method: its saved model config class
(``config_class``), how to build its networks (``build_modules``, ``"generator"`` always),
and how they turn pooled evidence into a floor probability (``predict``). The training
recipes of :mod:`flatlands.training` subclass the families and add the optimisation
(:class:`flatlands.training.objective.Objective`), so training and inference build one
network from one config and cannot drift apart.

The registry maps a method name to its family. The built-in families
(:data:`BUILTIN_FAMILY_MODULES`) are imported on the first lookup; a training recipe
registered under a new name (e.g. in a test) is a family too.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import typing
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

from torch import Tensor, nn

BUILTIN_FAMILY_MODULES: tuple[str, ...] = (
    "flatlands.inference.deterministic",
    "flatlands.inference.generative",
    "flatlands.inference.residual",
    "flatlands.inference.distilled",
)
"""Modules whose import registers the built-in families (``unet``, ``pconv_unet``, ``lama``,
``diffusion``, ``flow_matching``, ``fm_xattn``, ``fm_residual``,
``fm_residual_distilled``)."""

_FAMILIES: dict[str, type[ModelFamily]] = {}


class ModelFamily(ABC):
    """The inference side of a learned method family.

    Class attributes:
        name: method name (``"unet"``, ``"lama"``, ``"flow_matching"``, ...).
        config_class: the model config dataclass; its fields are the saved ``model`` config,
            presets via its ``paper()`` / ``cpu()`` classmethods.
    """

    name: ClassVar[str]
    config_class: ClassVar[type]

    def __init__(self, model_config: Any) -> None:
        if not isinstance(model_config, self.config_class):
            raise TypeError(
                f"{type(self).__name__} expects a {self.config_class.__name__}, "
                f"got {type(model_config).__name__}"
            )
        self.model_config = model_config

    @abstractmethod
    def build_modules(self) -> dict[str, nn.Module]:
        """The freshly initialised networks by name; must contain ``"generator"``."""

    @abstractmethod
    def predict(self, generator: nn.Module, observed_floor: Tensor, unobserved: Tensor) -> Tensor:
        """Floor probability in [0, 1], float32 ``(N, 1, h, w)``, from float ``(N, 1, h, w)``
        evidence in {0, 1}."""


def _builtin(cls: type) -> bool:
    return cls.__module__ in BUILTIN_FAMILY_MODULES


def register_family(cls: type[ModelFamily]) -> type[ModelFamily]:
    """Class decorator: register ``cls`` under ``cls.name``.

    A training recipe that subclasses a registered family leaves the family in place (the
    family is what inference needs); re-importing a module re-registers the same class.

    Raises:
        ValueError: no name, or another unrelated class already has the name.
    """
    name = getattr(cls, "name", "")
    if not name:
        raise ValueError(f"{cls.__name__} has no name")
    previous = _FAMILIES.get(name)
    if previous is None or previous is cls:
        _FAMILIES[name] = cls
    elif issubclass(cls, previous):
        pass  # a recipe of the registered family
    elif issubclass(previous, cls) or _builtin(cls):
        _FAMILIES[name] = cls  # the family itself arrives after one of its recipes
    elif (previous.__module__, previous.__qualname__) == (cls.__module__, cls.__qualname__):
        _FAMILIES[name] = cls  # the same class re-created by a re-import (e.g. under pytest)
    else:
        raise ValueError(f"model family name {name!r} registered twice")
    return cls


def load_builtin_families() -> None:
    """Import the built-in family modules (registering their families)."""
    for module in BUILTIN_FAMILY_MODULES:
        importlib.import_module(module)


def get_family(name: str) -> type[ModelFamily]:
    """The family registered under ``name``.

    Raises:
        KeyError: unknown name (the message lists the registered ones).
    """
    load_builtin_families()
    if name not in _FAMILIES:
        raise KeyError(f"unknown model family {name!r}; registered: {', '.join(_FAMILIES)}")
    return _FAMILIES[name]

def model_config_to_dict(model_config: Any) -> dict[str, Any]:
    """A model config dataclass as a JSON-ready dict (tuples become lists)."""
    if hasattr(model_config, "to_dict"):
        return dict(model_config.to_dict())
    if not dataclasses.is_dataclass(model_config):
        raise TypeError(f"model config must be a dataclass, got {type(model_config).__name__}")
    return json.loads(json.dumps(dataclasses.asdict(model_config)))


def _field_wants_tuple(annotation: Any) -> bool:
    origin = typing.get_origin(annotation)
    if annotation is tuple or origin is tuple:
        return True
    return any(_field_wants_tuple(arg) for arg in typing.get_args(annotation))


def model_field_names(config_class: type) -> frozenset[str]:
    """The keys of ``config_class``'s saved dict: its ``field_names()`` classmethod (a
    composed config saved flat) or its dataclass fields."""
    if hasattr(config_class, "field_names"):
        return frozenset(config_class.field_names())
    return frozenset(item.name for item in dataclasses.fields(config_class))


def split_model_fields(config_class: type, values: Mapping[str, Any]
                       ) -> tuple[dict[str, Any], dict[str, Any]]:
    """``values`` split into the fields of ``config_class`` and the rest.

    A saved ``model`` object holds the network's fields and, from training, the recipe's
    (loss weights, condition dropout, weight averaging); inference builds the family from
    the first part and leaves the rest to the recipe.
    """
    names = model_field_names(config_class)
    own = {key: value for key, value in values.items() if key in names}
    rest = {key: value for key, value in values.items() if key not in names}
    return own, rest


def model_config_from_dict(config_class: type, values: Mapping[str, Any]) -> Any:
    """Rebuild a model config dataclass from :func:`model_config_to_dict` output.

    Lists are turned back into tuples for fields annotated as tuples (JSON has no tuples).
    A ``from_dict`` classmethod on ``config_class`` takes precedence.
    """
    if hasattr(config_class, "from_dict"):
        return config_class.from_dict(dict(values))
    hints = typing.get_type_hints(config_class)
    known = {item.name for item in dataclasses.fields(config_class)}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"{config_class.__name__} has no fields {sorted(unknown)}")

    def convert(name: str, value: Any) -> Any:
        if isinstance(value, list) and _field_wants_tuple(hints.get(name)):
            return tuple(tuple(item) if isinstance(item, list) else item for item in value)
        return value

    return config_class(**{name: convert(name, value) for name, value in values.items()})
