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


def test_local_workers_get_this_process_thread_variables(monkeypatch):
    """Dask pins BLAS/OpenMP to one thread in its workers; a local cluster instead hands them the
    caller's own settings, so their floating-point results are the caller's (last bits included)."""
    dask = pytest.importorskip("dask")
    pytest.importorskip("distributed")  # (its defaults join dask's config on import)
    from nervecore.cluster import _THREAD_VARS, _worker_environ

    for k in _THREAD_VARS:
        monkeypatch.delenv(k, raising=False)
    env = _worker_environ(dask)
    assert not set(_THREAD_VARS) & set(env)
    assert env.get("MALLOC_TRIM_THRESHOLD_") == dask.config.get("distributed.nanny.pre-spawn-environ")["MALLOC_TRIM_THRESHOLD_"]
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    assert _worker_environ(dask)["OPENBLAS_NUM_THREADS"] == "2"
