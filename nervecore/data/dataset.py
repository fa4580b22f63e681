"""Dataset builds (one compressed .npz per shape plus a manifest) and the :class:`Dataset` reader.

A build is a plain map of :func:`build_one` over :func:`plan`'s work items, so any ``map``
(the builtin, a process pool, a Dask cluster's: :func:`dask_mapper`) can run it; the workers
write the shape files, the calling process alone the manifest. It is resumable: a shape whose
file exists is skipped (files are written atomically, so an existing file is complete). A bad
input never aborts the build; it is listed under ``failed`` in the manifest.

Each record is appended to ``manifest.journal.jsonl`` (flushed to disk) as its shape finishes,
so a killed build loses none: the next run (or ``dataset info``) merges the journal, and a
shape file without any record gets one read back from the file. ``manifest.json`` is written
when a build starts (with its options) and when it ends (the journal is then folded in and
removed). A resume with other options (source, input, seed, points, sharp angle) is refused
with a message naming the option: it would mix shapes of two builds.

:class:`Dataset` iterates the samples of a build (or any sample files) and encodes the
ground-truth :class:`~nervecore.grid.NerveGrid` on the fly at a chosen resolution.
"""

from __future__ import annotations

import functools
import json
import os
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, List, Optional, Sequence

import numpy as np

from ..io import atomic_write
from ..grid import Normalization
from .augment import Normalize
from .brep import DEFAULT_SHARP_ANGLE
from .shape import Shape

__all__ = ["SOURCES", "BuildItem", "BuildReport", "Sample", "Dataset", "plan", "build_one", "build", "dask_mapper",
           "read_manifest", "check_resume"]

SOURCES = ("synthetic", "abc", "step", "warehouse")
MANIFEST = "manifest.json"
JOURNAL = "manifest.journal.jsonl"
# build option -> how the command line spells it (a resume must not change any of them)
_FIXED = {"source": "--source", "input_dir": "--source DIR/--input", "seed": "--seed", "n_points": "--points",
          "sharp_angle": "--sharp-angle"}


@dataclass(frozen=True)
class BuildItem:
    """One shape to build: its output name and what it is made from (picklable)."""

    name: str
    source: str
    seed: int = 0
    inputs: tuple = ()


@dataclass
class BuildReport:
    """What a build did: files written now, files already there, inputs that failed."""

    out: Path
    built: List[dict] = field(default_factory=list)
    skipped: List[str] = field(default_factory=list)
    failed: List[dict] = field(default_factory=list)

    @property
    def seconds(self) -> List[float]:
        return [r["seconds"] for r in self.built]


def plan(source: str, input_dir=None, count: Optional[int] = None, seed: int = 0) -> List[BuildItem]:
    """The work items of a build, in a fixed order.

    synthetic: ``count`` parts with seeds ``seed, seed+1, ...``; warehouse: the same for standard
    parts from the bd_warehouse library (:mod:`.warehouse`); step: every ``*.step``/``*.stp``
    under ``input_dir``; abc: every ``*_trimesh_*.obj`` under ``input_dir`` paired with the
    ``*_features_*.yml`` of the same name (anywhere under ``input_dir``). ``count`` limits
    file sources too.
    """
    if source not in SOURCES:
        raise ValueError(f"unknown source {source!r}; expected one of {SOURCES}")
    if count is not None and count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    if source in ("synthetic", "warehouse"):
        if count is None:
            raise ValueError(f"a {source} build needs a count")
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        prefix = "synth" if source == "synthetic" else "warehouse"
        return [BuildItem(f"{prefix}_{s:07d}", source, seed=s) for s in range(seed, seed + count)]
    if input_dir is None:
        raise ValueError(f"a {source} build needs an input directory")
    root = Path(input_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such directory")
    items: List[BuildItem] = []
    if source == "step":
        files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in (".step", ".stp"))
        for p in files:
            items.append(BuildItem(_name(p, root), "step", seed=seed, inputs=(str(p),)))
    else:
        feats = {p.name: p for p in sorted(root.rglob("*_features_*.yml"))}
        for obj in sorted(root.rglob("*_trimesh_*.obj")):
            yml = feats.get(obj.name.replace("_trimesh_", "_features_")[: -len(".obj")] + ".yml")
            items.append(BuildItem(_name(obj, root).replace("_trimesh", ""), "abc", seed=seed,
                                   inputs=(str(obj), str(yml) if yml else "")))
    return items if count is None else items[:count]


def _name(path: Path, root: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    return "__".join(rel.parts)


def build_one(item: BuildItem, out_dir, n_points: int = 32768, sharp_angle: float = DEFAULT_SHARP_ANGLE) -> dict:
    """Build one shape and write ``out_dir/<name>.npz``; never raises for a bad input.

    Returns a record: name, status ("built" or "failed"), and file, num_points, num_curves,
    kinds, seconds, family (and part, for warehouse parts), and for B-Rep sources the hard
    negatives (``rejected_edges`` by reason, ``faces`` by surface type; see :mod:`.brep`) (built)
    or error (failed).
    """
    from .brep import BRepOptions

    start = time.perf_counter()
    out = Path(out_dir) / f"{item.name}.npz"
    try:
        opts = BRepOptions(n_points=n_points, sharp_angle=sharp_angle)
        if item.source == "synthetic":
            from .synthetic import synthetic_shape

            shape = synthetic_shape(item.seed, n_points=n_points, options=opts)
        elif item.source == "warehouse":
            from .warehouse import warehouse_shape

            shape = warehouse_shape(item.seed, n_points=n_points, options=opts)
        elif item.source == "step":
            from .readers import from_step

            shape = from_step(item.inputs[0], n_points=n_points, seed=item.seed, options=opts)
        elif item.source == "abc":
            from .readers import from_abc

            obj, yml = item.inputs
            if not yml:
                raise FileNotFoundError(f"{obj}: no matching *_features_*.yml file")
            shape = from_abc(obj, yml, n_points=n_points, seed=item.seed)
        else:
            raise ValueError(f"unknown source {item.source!r}")
        if shape.num_curves == 0:
            raise ValueError("no sharp curves")
        shape = shape.replace(name=item.name)
        shape.save(out)
    except (KeyboardInterrupt, SystemExit, ImportError):
        raise
    except Exception as exc:  # a bad input: list it, keep building
        return {"name": item.name, "status": "failed", "inputs": list(item.inputs),
                "error": f"{type(exc).__name__}: {exc}".strip()}
    return {
        "name": item.name,
        "status": "built",
        "file": out.name,
        "num_points": shape.num_points,
        "num_curves": shape.num_curves,
        "kinds": dict(sorted(Counter(shape.kinds).items())),
        "seconds": round(time.perf_counter() - start, 4),
        "family": shape.meta.get("family"),
        **({"part": shape.meta["part"]} if "part" in shape.meta else {}),
        **{k: shape.meta[k] for k in ("rejected_edges", "faces") if k in shape.meta},
    }


def build(source: str, out, input_dir=None, count: Optional[int] = None, seed: int = 0, workers: int = 1,
          n_points: int = 32768, sharp_angle: float = DEFAULT_SHARP_ANGLE, progress: bool = True,
          mapper: Optional[Callable] = None) -> BuildReport:
    """Build a dataset into ``out``: one ``<name>.npz`` per shape and ``manifest.json``.

    ``mapper(fn, items)`` runs the map (default: the builtin for one worker, a process pool
    for more); shapes whose file already exists are skipped.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a directory")
    items = plan(source, input_dir=input_dir, count=count, seed=seed)
    params = {"source": source, "input_dir": None if input_dir is None else str(input_dir), "count": count,
              "seed": seed, "n_points": n_points, "sharp_angle": sharp_angle}
    previous = read_manifest(out) if out.is_dir() else {}
    check_resume(out, previous.get("params"), params)
    out.mkdir(parents=True, exist_ok=True)
    report = BuildReport(out=out)
    todo = []
    for item in items:
        if (out / f"{item.name}.npz").is_file():
            report.skipped.append(item.name)
        else:
            todo.append(item)
    fn = functools.partial(build_one, out_dir=str(out), n_points=n_points, sharp_angle=sharp_angle)
    bar = _progress(len(items), initial=len(report.skipped), enabled=progress, desc=f"dataset {source}")
    pool = None
    if mapper is None:
        if workers > 1 and len(todo) > 1:
            import multiprocessing

            pool = multiprocessing.get_context("spawn").Pool(min(workers, len(todo)))
            mapper = functools.partial(pool.imap_unordered, chunksize=1)
        else:
            mapper = map
    _write_manifest(out, params, items, BuildReport(out=out), previous)  # the options, before any shape
    try:
        with open(out / JOURNAL, "a", encoding="utf-8") as journal:
            for record in mapper(fn, todo):
                journal.write(json.dumps(record, sort_keys=True) + "\n")
                journal.flush()
                os.fsync(journal.fileno())
                (report.built if record["status"] == "built" else report.failed).append(record)
                bar.update(record["name"])
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
            pool.join()
        _write_manifest(out, params, items, report, previous)
    return report


def dask_mapper(client) -> Callable:
    """A ``mapper`` for :func:`build` that runs every item on a Dask cluster (``client`` a
    ``distributed.Client``, e.g. from :func:`nervecore.cluster.dask_client`) and yields the
    records as the shapes finish (their files are written by the workers)."""

    def mapper(fn, items):
        from distributed import as_completed

        futures = client.map(fn, list(items), pure=False)
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.cancel(futures)

    return mapper


def check_resume(out: Path, old: Optional[dict], new: dict) -> None:
    """ValueError naming the first option that differs from the build already in ``out``."""
    if not isinstance(old, dict):
        return
    for key, flag in _FIXED.items():
        same = old.get(key) == new[key]
        if key == "input_dir" and old.get(key) and new[key]:
            same = Path(old[key]).resolve() == Path(new[key]).resolve()
        if key in old and not same:
            raise ValueError(f"{out}: built with {flag} {old[key]}, this run asks for {new[key]}; resuming "
                             f"with other options would mix two builds (use the same options or another --out)")


def read_manifest(out: Path) -> dict:
    """The manifest of ``out`` with the records of its journal (a killed build's) merged in;
    {} without either. A damaged manifest reads as {} (it is rebuilt from the journal and files)."""
    doc = _read_manifest(out)
    journal = out / JOURNAL
    if not journal.is_file():
        return doc
    records = {}
    for line in journal.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by a kill
        if isinstance(rec, dict) and isinstance(rec.get("name"), str):
            records[rec["name"]] = rec
    samples = [r for r in doc.get("samples", []) if isinstance(r, dict) and r.get("name") not in records]
    samples += [r for r in records.values() if r.get("status") == "built"]
    failed = [r for r in doc.get("failed", []) if isinstance(r, dict) and r.get("name") not in records]
    failed += [r for r in records.values() if r.get("status") == "failed"]
    return {**doc, "samples": samples, "num_samples": len(samples), "failed": failed}


def _read_manifest(out: Path) -> dict:
    path = out / MANIFEST
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return {}  # a damaged manifest is rebuilt from the files
    return doc if isinstance(doc, dict) else {}


def _record_from_file(path: Path) -> dict:
    """The manifest record of a shape file that has none (a build killed after writing it)."""
    from .readers import load_sample

    try:
        shape = load_sample(path)
    except (OSError, ValueError) as exc:
        return {"name": path.stem, "status": "built", "file": path.name, "error": f"unreadable: {exc}"}
    return {"name": path.stem, "status": "built", "file": path.name, "num_points": shape.num_points,
            "num_curves": shape.num_curves, "kinds": dict(sorted(Counter(shape.kinds).items())),
            "family": shape.meta.get("family"), **({"part": shape.meta["part"]} if "part" in shape.meta else {}),
            **{k: shape.meta[k] for k in ("rejected_edges", "faces") if k in shape.meta}}


def _write_manifest(out: Path, params: dict, items: Sequence[BuildItem], report: BuildReport, previous: dict) -> None:
    """Merge this run's records with the previous manifest's; order follows the plan."""
    old = {r["name"]: r for r in previous.get("samples", []) if isinstance(r, dict) and isinstance(r.get("name"), str)}
    new = {r["name"]: r for r in report.built}
    failed = {r["name"]: r for r in report.failed}
    samples = []
    names = [it.name for it in items] + sorted(set(old) - {it.name for it in items})
    for name in names:
        if name in new:
            samples.append(new[name])
        elif (out / f"{name}.npz").is_file():
            samples.append(old[name] if name in old else _record_from_file(out / f"{name}.npz"))
    doc = {"format": "nervecore-dataset", "version": 1, "params": params,
           "num_samples": len(samples), "samples": samples,
           "failed": [failed[n] for n in (it.name for it in items) if n in failed]}
    with atomic_write(out / MANIFEST, "w") as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")
    (out / JOURNAL).unlink(missing_ok=True)  # its records (read into ``previous``, or this run's) are in the manifest


class _progress:
    """tqdm when it is installed, else a line every few percent on stderr."""

    def __init__(self, total: int, initial: int, enabled: bool, desc: str):
        self.total, self.done, self.enabled, self.desc = total, initial, enabled, desc
        self._bar = None
        self._next = 0
        if not enabled:
            return
        try:
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=initial, desc=desc, unit="shape", file=sys.stderr)
        except ImportError:
            print(f"{desc}: {initial}/{total} already built", file=sys.stderr)

    def update(self, name: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(1)
        elif self.done >= self._next or self.done == self.total:
            print(f"{self.desc}: {self.done}/{self.total} ({name})", file=sys.stderr)
            self._next = self.done + max(1, self.total // 20)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


# ----------------------------------------------------------------------------- reading


@dataclass
class Sample:
    """What training consumes: points, curves (and kinds, normals), and the GT grid."""

    name: str
    points: np.ndarray
    curves: List[np.ndarray]
    kinds: List[str]
    normals: Optional[np.ndarray] = None
    grid: object = None  # a NerveGrid, or None when the dataset does not encode
    transform: Optional[Normalization] = None  # the shape's frame: shape = transform.to_grid(source)

    @classmethod
    def from_shape(cls, shape: Shape, grid=None) -> "Sample":
        return cls(shape.name, shape.points, shape.curves, shape.kinds, shape.normals, grid, shape.transform)


class Dataset:
    """The samples of a build (``root/manifest.json``, else every ``*.npz`` in ``root``), a
    packed shard (one .npz of many shapes, :mod:`.shard`: ``nervecore dataset pack``) or a
    list of sample files, each loaded with :func:`~nervecore.data.readers.load_sample` (a
    shard's shapes from memory, points float32), augmented, and encoded at ``resolution``
    (``None``: no grid). ``normalize=extent`` first re-normalises every shape (points and
    curves together) for files whose curves are not inside the grid [-1, 1]^3 (the dev set's
    curves reach 1.00004); by default shapes are used as stored and a curve outside the grid is
    an error naming the file.

    Augmentation is seeded per item from ``(seed, epoch, index)``; call :meth:`set_epoch`
    to draw new variations while keeping every run reproducible.
    """

    def __init__(self, root, resolution: Optional[int] = 32, augment: Optional[Callable] = None, seed: int = 0,
                 normalize: Optional[float] = None):
        self.shard = None  # a .shard.Shard when root is a packed shard (then paths is empty)
        if isinstance(root, (str, Path)):
            root = Path(root)
            if root.is_dir():
                self.paths = _dataset_files(root)
            elif root.is_file():
                from .shard import Shard, is_shard

                if is_shard(root):
                    self.shard, self.paths = Shard(root), []
                else:
                    self.paths = [root]
            else:
                raise FileNotFoundError(f"{root}: no such dataset directory or file")
        else:
            self.paths = [Path(p) for p in root]
        if resolution is not None:
            from ..grid import cube_size

            cube_size(resolution)  # validates
        self.resolution = resolution
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        self.normalize = None if normalize is None else Normalize(float(normalize))

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.shard) if self.shard is not None else len(self.paths)

    def where(self, index: int) -> str:
        """How errors name item ``index``: its file, or ``SHARD.npz[name]``."""
        return self.shard.where(index) if self.shard is not None else str(self.paths[index])

    def shape(self, index: int) -> Shape:
        """The stored shape, augmented (no grid)."""
        from .readers import load_sample

        shape = self.shard.shape(index) if self.shard is not None else load_sample(self.paths[index])
        if self.normalize is not None:
            shape = self.normalize(shape)
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, self.epoch, index])
            shape = self.augment(shape, rng)
        return shape

    def __getitem__(self, index: int) -> Sample:
        if not -len(self) <= index < len(self):
            raise IndexError(f"dataset index {index} out of range for {len(self)} samples")
        index %= len(self)
        shape = self.shape(index)
        grid = None
        if self.resolution is not None:
            from ..grid import encode

            try:
                grid = encode(shape.curves, self.resolution)
            except ValueError as exc:
                raise ValueError(f"{self.where(index)}: {exc}") from exc
        return Sample.from_shape(shape, grid)

    def __iter__(self) -> Iterator[Sample]:
        for i in range(len(self)):
            yield self[i]


def _dataset_files(root: Path) -> List[Path]:
    """The manifest's shape files (with a killed build's journalled ones), else every ``*.npz``."""
    if (root / MANIFEST).is_file():
        try:
            doc = read_manifest(root)
            if isinstance(doc.get("samples"), list):
                files = [root / r["file"] for r in doc["samples"] if isinstance(r, dict) and isinstance(r.get("file"), str)]
                return [p for p in files if p.is_file()]
        except (OSError, KeyError, TypeError, ValueError):
            pass
    return sorted(p for p in root.glob("*.npz") if p.is_file())
