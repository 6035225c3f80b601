"""Errors raised on bad input: each names the file (or observation) and the rule broken."""

from __future__ import annotations


class FlatLandsDataError(ValueError):
    """Bad FlatLands input. ``where`` is the file or observation, ``rule`` the rule broken."""

    def __init__(self, where: str, rule: str) -> None:
        self.where = str(where)
        self.rule = rule
        super().__init__(f"{self.where}: {rule}")


class InvariantError(FlatLandsDataError):
    """An observation violates one of the map invariants of SPEC §2."""
