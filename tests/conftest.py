"""Shared test set-up: a deterministic hypothesis profile and the location of the dev data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Deterministic by default (derandomize) so CI and local runs see the same examples;
# HYPOTHESIS_PROFILE=dev explores randomly with more examples.
settings.register_profile(
    "ci",
    derandomize=True,
    max_examples=60,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile("dev", max_examples=300, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    """The workspace's shared folder (papers, dev data); absent in a user's clone."""
    env = os.environ.get("NERVECORE_SHARED")
    return Path(env) if env else (REPO / ".." / "shared").resolve()


@pytest.fixture(scope="session")
def abc_dev_dir() -> Path:
    """The ABC dev set, or a clean skip when this checkout has no ../shared."""
    d = shared_dir() / "data" / "abc-dev"
    if not d.is_dir() or not any(d.glob("*.npz")):
        pytest.skip(f"ABC dev set not found at {d} (set NERVECORE_SHARED)")
    return d
