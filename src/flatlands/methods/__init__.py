"""Completion methods behind one interface (:class:`CompletionMethod`)."""

from flatlands.methods.base import CompletionMethod, observation_seed, resolve_seeds
from flatlands.methods.registry import create_method, method_classes, register_method

__all__ = [
    "CompletionMethod",
    "create_method",
    "method_classes",
    "observation_seed",
    "register_method",
    "resolve_seeds",
]
