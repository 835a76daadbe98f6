"""Fixtures of the experiments tests (helpers are in helpers.py)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def store_dir(tmp_path) -> Path:
    return tmp_path / "store"
