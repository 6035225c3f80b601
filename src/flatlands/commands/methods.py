"""``flatlands methods``: list the registered completion methods."""

from __future__ import annotations

import argparse

from flatlands.methods import method_classes
from flatlands.zoo import shipped_models


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "methods", help="list the registered completion methods",
        description="List the registered completion methods with their kind.",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    shipped = {(m.method, m.conditioning) for m in shipped_models() if m.default}
    for name, cls in method_classes().items():
        kind = "stochastic" if cls.stochastic else "deterministic"
        weights = "no checkpoint"
        if cls.needs_checkpoint:
            ships = [c for method, c in sorted(shipped) if method == name]
            weights = f"shipped ({', '.join(ships)})" if ships else "needs --checkpoint"
        summary = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        print(f"{name:<16} {kind:<13} {weights:<22} {summary}")
    return 0
