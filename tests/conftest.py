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


def pytest_configure(config):
    config.addinivalue_line("markers", "internal_error: the test provokes exit code 70 on purpose")


@pytest.fixture(autouse=True)
def _internal_errors_are_defects(request, monkeypatch):
    """Exit code 70 (an internal error: a bug) fails every test that does not provoke it on purpose
    (marker ``internal_error``), whatever exit code the test itself expected: no catch-all can
    turn a bug into a passing test."""
    if request.node.get_closest_marker("internal_error"):
        yield
        return
    import nervecore.cli as cli

    seen = []
    real = cli.bug_report

    def record(command, exc):
        seen.append(exc)
        return real(command, exc)

    monkeypatch.setattr(cli, "bug_report", record)
    yield
    if seen:
        pytest.fail(f"an internal error (exit code 70) happened: {type(seen[0]).__name__}: {seen[0]}")
