"""The training recipe of a learned method family (the shared :class:`Objective` interface).

The training loop (:mod:`flatlands.training.loop`) is shared by every learned method and
takes its networks, optimizer groups, loss and inference rule from an objective registered
here by method name. Batches given to :meth:`Objective.training_step` hold float32
``(N, 1, r, r)`` maps in {0, 1} (``observed_floor``, ``unobserved``, ``floor``, ``valid``,
``eval_mask``) at the training resolution ``r`` (see :mod:`flatlands.inference.evidence`).

Loss normalisation (:func:`masked_bce`, :func:`masked_l1`): the mean over an observation's
M_eval cells, then the mean over the observations of the batch whose M_eval is not empty
(an empty one contributes 0 and is not counted). With equal per-rank batches, DDP's
gradient averaging then equals single-process training on the global batch.

An objective has two configs: the family's model config (the networks, and what inference
needs), and its training recipe (:attr:`Objective.recipe_class`: loss weights, condition
dropout, weight averaging), which only training reads. The saved ``model`` object of a
``config.json`` holds the fields of both, flat (:meth:`Objective.saved_model`,
:meth:`Objective.from_saved`).
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from abc import abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.optim import Optimizer

from flatlands.inference.family import (
    ModelFamily,
    model_config_from_dict,
    model_config_to_dict,
    model_field_names,
    register_family,
    split_model_fields,
)

_OBJECTIVES: dict[str, type[Objective]] = {}


class Objective(ModelFamily):
    """A method family's training recipe: a :class:`~flatlands.inference.family.ModelFamily`
    (network, config, inference rule) plus the optimisation. Subclasses are registered by
    method name (:func:`register_objective`), and also as families when their name is new.

    Class attributes:
        name: method name (``"unet"``, ``"pconv_unet"``, ``"lama"``).
        config_class: the model config dataclass; presets via its ``paper()`` / ``cpu()``
            classmethods.
        recipe_class: the training recipe dataclass (None: the objective has no options);
            presets via its ``paper()`` / ``cpu()`` classmethods where it has them, else its
            defaults.

    Args:
        model_config: an instance of ``config_class``.
        recipe: an instance of ``recipe_class`` (default: its defaults).
    """

    recipe_class: ClassVar[type | None] = None

    find_unused_parameters: ClassVar[bool] = False
    """Passed to DDP: set it when some trainable parameters get no gradient in a step."""

    def __init__(self, model_config: Any, recipe: Any = None) -> None:
        super().__init__(model_config)
        if self.recipe_class is None:
            if recipe is not None:
                raise TypeError(f"{type(self).__name__} takes no training recipe")
        elif recipe is None:
            recipe = self.recipe_class()
        elif not isinstance(recipe, self.recipe_class):
            raise TypeError(f"{type(self).__name__} expects a {self.recipe_class.__name__}, "
                            f"got {type(recipe).__name__}")
        self.recipe = recipe

    @classmethod
    def preset_recipe(cls, preset: str) -> Any:
        """The recipe of preset ``paper`` or ``cpu`` (None without a recipe class)."""
        if cls.recipe_class is None:
            return None
        make = getattr(cls.recipe_class, preset, None)
        return cls.recipe_class() if make is None else make()

    @classmethod
    def preset_model(cls, preset: str) -> dict[str, Any]:
        """The flat saved ``model`` object of preset ``paper`` or ``cpu``."""
        return _flat(getattr(cls.config_class, preset)(), cls.preset_recipe(preset))

    def saved_model(self) -> dict[str, Any]:
        """The flat ``model`` object saved in ``config.json``: the model config's fields,
        then the recipe's."""
        return _flat(self.model_config, self.recipe)

    @classmethod
    def from_saved(cls, values: Mapping[str, Any]) -> Objective:
        """The objective of a flat ``model`` object (:meth:`saved_model`); recipe fields it
        lacks take their defaults (folders saved before a field existed).

        Raises:
            ValueError: a field of neither config, a value of another type than its field's
                (:meth:`field_problem`), or a value a config rejects.
        """
        for name, value in values.items():
            problem = cls.field_problem(name, value)
            if problem is not None:
                raise ValueError(problem)
        model, rest = split_model_fields(cls.config_class, values)
        recipe_values = {} if cls.recipe_class is None else rest
        recipe = None if cls.recipe_class is None else \
            model_config_from_dict(cls.recipe_class, recipe_values)
        return cls(model_config_from_dict(cls.config_class, model), recipe)

    @classmethod
    def field_types(cls) -> dict[str, Any]:
        """The fields of the flat saved ``model`` object (the model config's, then the
        recipe's) with their annotations (``Any`` where a config does not say)."""
        owners = (cls.config_class,) if cls.recipe_class is None else \
            (cls.config_class, cls.recipe_class)
        return {name: annotation for owner in owners
                for name, annotation in _saved_field_types(owner).items()}

    @classmethod
    def field_problem(cls, name: str, value: Any) -> str | None:
        """Why ``value`` (as read from JSON) cannot be the ``model`` field ``name``: a field of
        neither config, or a value of another type than the field's; None when it can be
        (the configs' own checks of its range still apply)."""
        owners = " nor ".join(item.__name__ for item in (cls.config_class, cls.recipe_class)
                              if item is not None)
        known = cls.field_types()
        if name not in known:
            verb = f"neither {owners} has a field" if cls.recipe_class else f"{owners} has no field"
            return f"{verb} {name!r} (fields: {', '.join(sorted(known))})"
        if _fits(value, known[name]):
            return None
        shown = json.dumps(value, default=repr)
        return (f"{name} must be {_describe(known[name])}, got "
                f"{'the string ' if isinstance(value, str) else ''}{shown}")


    def optimizer_modules(self) -> dict[str, list[str]]:
        """Optimizer name -> names of the modules whose parameters it updates."""
        return {"generator": ["generator"]}

    def optimizer_options(self) -> dict[str, dict[str, Any]]:
        """Optimizer name -> AdamW keyword overrides (``lr``, ``betas``, ``weight_decay``) of
        the training config's values, plus ``lr_scale`` (a factor on the learning rate);
        default none (a GAN may give its own betas or a slower discriminator)."""
        return {}

    @abstractmethod
    def training_step(
        self,
        modules: dict[str, nn.Module],
        optimizers: dict[str, Optimizer],
        batch: dict[str, Tensor],
        step: int,
    ) -> dict[str, float]:
        """One optimisation step on ``batch`` (float32 ``(N, 1, r, r)`` maps).

        Does ``zero_grad`` / ``backward`` / ``optimizer.step`` itself (GANs alternate D and
        G). ``modules`` may be DDP-wrapped: call them, don't reach into attributes.

        Returns:
            logged scalars; must include ``"loss"``.
        """



def _flat(model_config: Any, recipe: Any) -> dict[str, Any]:
    values = model_config_to_dict(model_config)
    if recipe is not None:
        values.update(model_config_to_dict(recipe))
    return values


def _saved_field_types(config_class: type) -> dict[str, Any]:
    """The saved fields of ``config_class`` (:func:`model_field_names`) with their annotations;
    a field holding a config saved flat (a diffusion config's network) gives its own fields."""
    names = model_field_names(config_class)
    found: dict[str, Any] = {}
    if dataclasses.is_dataclass(config_class):
        try:
            hints = typing.get_type_hints(config_class)
        except (NameError, TypeError):  # an annotation this module cannot resolve
            hints = {}
        for item in dataclasses.fields(config_class):
            annotation = hints.get(item.name, Any)
            if item.name in names:
                found[item.name] = annotation
            elif isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
                found.update(_saved_field_types(annotation))
    return {name: found.get(name, Any) for name in sorted(names)}


_PLURALS: dict[Any, str] = {int: "integers", float: "numbers", str: "strings", bool: "booleans"}


def _fits(value: Any, annotation: Any) -> bool:
    """Whether a JSON ``value`` can be given for a field annotated ``annotation`` (types the
    check does not know pass: the config's own checks decide)."""
    origin, arguments = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, argument) for argument in arguments)
    if annotation is type(None):
        return value is None
    if annotation is bool:
        return isinstance(value, bool)
    if annotation in (int, float):  # JSON 1 is an int; a float field takes it too
        kinds = (int,) if annotation is int else (int, float)
        return isinstance(value, kinds) and not isinstance(value, bool)
    if annotation is str:
        return isinstance(value, str)
    if annotation is tuple or origin is tuple:
        if not isinstance(value, list | tuple):
            return False
        if len(arguments) == 2 and arguments[1] is Ellipsis:
            return all(_fits(item, arguments[0]) for item in value)
        return not arguments or (len(arguments) == len(value) and
                                 all(map(_fits, value, arguments)))
    if isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
        return isinstance(value, dict | annotation)
    return True


def _describe(annotation: Any) -> str:
    """What :func:`_fits` accepts for ``annotation``, in words (``an integer``)."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return " or ".join(_describe(argument) for argument in typing.get_args(annotation))
    if annotation is tuple or typing.get_origin(annotation) is tuple:
        arguments = typing.get_args(annotation)
        if len(arguments) == 2 and arguments[1] is Ellipsis and arguments[0] in _PLURALS:
            return f"a list of {_PLURALS[arguments[0]]}"
        return "a list"
    if isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
        return f"an object of {annotation.__name__} fields"
    words = {type(None): "null", bool: "true or false", int: "an integer", float: "a number",
             str: "a string"}
    return words.get(annotation, str(annotation))


def register_objective(cls: type[Objective]) -> type[Objective]:
    """Class decorator: register ``cls`` under ``cls.name``."""
    name = getattr(cls, "name", "")
    if not name:
        raise ValueError(f"{cls.__name__} has no name")
    if name in _OBJECTIVES and _OBJECTIVES[name] is not cls:
        previous = _OBJECTIVES[name]
        # re-importing a module (e.g. under pytest) re-creates the class: same qualified name
        if (previous.__module__, previous.__qualname__) != (cls.__module__, cls.__qualname__):
            raise ValueError(f"objective name {name!r} registered twice")
    _OBJECTIVES[name] = cls
    register_family(cls)
    return cls


def objective_names() -> tuple[str, ...]:
    """The names of the registered objectives (built-in objective modules imported first)."""
    from flatlands.training import load_builtin_objectives

    load_builtin_objectives()
    return tuple(_OBJECTIVES)


def get_objective(name: str) -> type[Objective]:
    """The objective registered under ``name`` (built-in objective modules are imported first).

    Raises:
        KeyError: unknown name (the message lists the registered ones).
    """
    if name not in _OBJECTIVES:
        from flatlands.training import load_builtin_objectives

        load_builtin_objectives()
    if name not in _OBJECTIVES:
        raise KeyError(f"unknown objective {name!r}; registered: {', '.join(_OBJECTIVES)}")
    return _OBJECTIVES[name]




def _masked_mean(per_cell: Tensor, eval_mask: Tensor) -> Tensor:
    """Mean over observations of the per-observation mean of ``per_cell`` on ``eval_mask``.

    Observations with an empty mask contribute 0 and are not counted; an all-empty batch
    gives 0 (still connected to the graph, so ``backward`` works).
    """
    if per_cell.shape != eval_mask.shape:
        raise ValueError(
            f"loss map {tuple(per_cell.shape)} and eval_mask {tuple(eval_mask.shape)} differ"
        )
    mask = eval_mask.to(per_cell.dtype)
    # where() rather than multiplication: inf/NaN outside M_eval must not leak in
    total = torch.where(mask > 0, per_cell, torch.zeros_like(per_cell)).flatten(1).sum(1)
    cells = mask.flatten(1).sum(1)
    counted = cells > 0
    per_observation = total / cells.clamp(min=1)
    return per_observation.sum() / counted.sum().clamp(min=1)


def masked_bce(logits: Tensor, target: Tensor, eval_mask: Tensor) -> Tensor:
    """Binary cross-entropy with logits on M_eval, normalised per observation.

    Args:
        logits: float ``(N, 1, h, w)`` (any shape with the batch first).
        target: floor F*, float/bool in {0, 1}, same shape.
        eval_mask: M_eval, bool/float in {0, 1}, same shape.

    Returns:
        scalar: mean over observations (with non-empty M_eval) of the mean BCE on M_eval (nats).
    """
    per_cell = F.binary_cross_entropy_with_logits(logits, target.to(logits.dtype), reduction="none")
    return _masked_mean(per_cell, eval_mask)


def masked_l1(prediction: Tensor, target: Tensor, eval_mask: Tensor) -> Tensor:
    """Absolute error on M_eval, normalised per observation like :func:`masked_bce`.

    Args:
        prediction: float ``(N, 1, h, w)`` (e.g. a floor probability).
        target: float/bool in {0, 1}, same shape.
        eval_mask: M_eval, bool/float in {0, 1}, same shape.

    Returns:
        scalar: mean over observations (with non-empty M_eval) of the mean |prediction - target|.
    """
    per_cell = (prediction - target.to(prediction.dtype)).abs()
    return _masked_mean(per_cell, eval_mask)


def masked_mse(prediction: Tensor, target: Tensor, eval_mask: Tensor) -> Tensor:
    """Squared error on M_eval, normalised per observation like :func:`masked_bce`.

    Args:
        prediction: float ``(N, 1, h, w)`` (e.g. predicted noise or velocity).
        target: float, same shape.
        eval_mask: M_eval, bool/float in {0, 1}, same shape.

    Returns:
        scalar: mean over observations (with non-empty M_eval) of the mean squared error.
    """
    per_cell = (prediction - target.to(prediction.dtype)).square()
    return _masked_mean(per_cell, eval_mask)
