"""Shared fixtures: a hand-built release of rectangle observations (see layouts.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flatlands.io.release import write_release

from .layouts import LAYOUTS, make_observation


@pytest.fixture(scope="module")
def release(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("release")
    write_release([make_observation(layout) for layout in LAYOUTS], root)
    return root


