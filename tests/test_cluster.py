"""--scheduler specs (nervecore.cluster): local:N or an address; bad specs are one-line errors."""
import pytest

from nervecore.cluster import parse_scheduler


@pytest.mark.parametrize("spec, expected", [
    ("local:1", ("local", 1)),
    ("local:16", ("local", 16)),
    (" local:2 ", ("local", 2)),
    ("tcp://10.0.0.1:8786", ("address", "tcp://10.0.0.1:8786")),
    ("scheduler.json", ("address", "scheduler.json")),
])
def test_parse_scheduler(spec, expected):
    assert parse_scheduler(spec) == expected


@pytest.mark.parametrize("spec, message", [
    ("", "empty"),
    ("local:0", "1-1024"),
    ("local:5000", "1-1024"),
    ("local", "local:N"),
    ("local:two", "local:N"),
])
def test_bad_scheduler_specs(spec, message):
    with pytest.raises(ValueError, match=message) as exc:
        parse_scheduler(spec)
    assert "\n" not in str(exc.value)
