"""Record, or compare against a record, what the network side computes (issue #14's "same outputs").

    python benchmarks/network_identity.py record OUT.npz [--backends numpy,torch,jax] [--dev DIR] [--train DIR]
    python benchmarks/network_identity.py compare OUT.npz NEW.npz

``record`` stores, with the packaged weights (``nervecore/weights/default-r32.npz``), the
predicted dense outputs of the 14 dev clouds (``occupancy_prob``, ``orientation_prob``, ``points``
of the predicted grid) per backend, and for torch and JAX the weights and the per-step losses of
a tiny model (width 8, resolution 16, seed 0) after one epoch of ``fit()`` and of
``fit(batch_size=2)`` on the first 3 samples of the held-out synthetic split. ``compare`` prints
the max abs difference of every array group per backend and exits 1 unless all are 0.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

DEV = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "abc-dev"
TRAIN = Path(__file__).resolve().parents[1] / ".." / "data" / "val330"


def record(out: Path, backends, dev: Path = DEV, train: Path = TRAIN) -> None:
    from nervecore import load_model, create_model
    from nervecore.data import Dataset

    data = {}
    clouds = sorted(Path(dev).glob("*.npz"))
    if not clouds:
        raise SystemExit(f"no dev clouds (*.npz) in {dev}")
    for backend in backends:
        model = load_model(backend)
        for f in clouds:
            grid = model.predict(np.load(f)["points"])
            for key in ("occupancy_prob", "orientation_prob", "points"):
                data[f"predict/{backend}/{f.stem}/{key}"] = np.asarray(getattr(grid, key))
        print(f"{backend}: {len(clouds)} dev clouds", flush=True)
        if backend == "numpy":
            continue
        ds = Dataset(train, resolution=16)
        samples = [ds[i] for i in range(3)]
        for bs in (1, 2):
            m = create_model(backend, resolution=16, seed=0, width=8)
            steps = []
            hist = m.fit(samples, epochs=1, batch_size=bs, progress=lambda s, t, p: steps.append(
                [p["loss"], p["occupancy"], p["orientation"], p["point"]]))
            data[f"fit/{backend}/bs{bs}/losses"] = np.asarray(steps, dtype=np.float64)
            data[f"fit/{backend}/bs{bs}/history"] = np.asarray(hist, dtype=np.float64)
            for n, w in m.get_weights().items():
                data[f"fit/{backend}/bs{bs}/weight/{n}"] = w
            print(f"{backend}: fit batch {bs}: {hist}", flush=True)
    np.savez(out, **data)


def compare(a: Path, b: Path) -> int:
    da, db = np.load(a), np.load(b)
    bad = sorted(set(da.files) ^ set(db.files))
    if bad:
        print("keys differ:", bad[:10])
        return 1
    groups = {}
    for k in da.files:
        g = "/".join(k.split("/")[:3]) if k.startswith("fit/") else "/".join(k.split("/")[:2])
        d = float(np.max(np.abs(da[k].astype(np.float64) - db[k].astype(np.float64)))) if da[k].size else 0.0
        same = np.array_equal(da[k], db[k])
        m, s = groups.get(g, (0.0, True))
        groups[g] = (max(m, d), s and same)
    for g, (m, s) in sorted(groups.items()):
        print(f"{g:28s} max abs diff {m:.3g}  {'bit-identical' if s else 'DIFFERENT'}")
    return 0 if all(s for _, s in groups.values()) else 1


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out", type=Path)
    r.add_argument("--backends", default="numpy,torch,jax")
    r.add_argument("--dev", type=Path, default=DEV, help="folder of dev clouds (*.npz with points)")
    r.add_argument("--train", type=Path, default=TRAIN, help="a dataset folder (the first 3 samples train)")
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = p.parse_args(argv)
    if args.cmd == "record":
        record(args.out, args.backends.split(","), args.dev, args.train)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
