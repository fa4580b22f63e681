"""Data-parallel training ranks for ``nervecore train``: torchrun's environment, the process
group, and the ``--devices N`` launcher.

Under ``torchrun`` (or ``python -m torch.distributed.run``) every rank runs the same
``nervecore train`` command; :func:`world` reads ``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK``
from the environment torchrun sets, :func:`init` joins the default process group (gloo for
the CPU, NCCL for CUDA; multi-node runs use torchrun's own ``--nnodes``/``--rdzv-*`` flags).
:func:`launch` is ``--devices N`` on one machine: it runs torchrun's ``--standalone``
rendezvous with N processes on the same command line.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from typing import List, Sequence

__all__ = ["World", "world", "init", "finish", "launch", "any_rank", "barrier", "argv_of"]


@dataclass(frozen=True)
class World:
    """This process's place among the data-parallel ranks (one process: rank 0 of 1)."""

    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        """Rank 0: the one that writes logs, checkpoints and validation."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.size > 1


def world() -> World:
    """The ranks torchrun describes in the environment (rank 0 of 1 without torchrun)."""
    try:
        size = int(os.environ.get("WORLD_SIZE", "1"))
        rank = int(os.environ.get("RANK", "0"))
        local = int(os.environ.get("LOCAL_RANK", "0"))
    except ValueError:
        raise ValueError("RANK, WORLD_SIZE and LOCAL_RANK must be integers (as torchrun sets them)") from None
    if size < 1 or not 0 <= rank < size:
        raise ValueError(f"RANK {rank} / WORLD_SIZE {size}: not a valid torchrun environment")
    return World(rank, size, local)


def init(w: World, device: str) -> None:
    """Join torch.distributed's default process group (gloo on the CPU, NCCL on CUDA)."""
    import torch.distributed as dist

    if w.distributed and not dist.is_initialized():
        if device.startswith("cuda"):
            import torch

            torch.cuda.set_device(device)  # NCCL's collectives (and barriers) on this rank's GPU
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")


def finish(w: World) -> None:
    """Leave the process group (after a last barrier)."""
    if not w.distributed:
        return
    import torch.distributed as dist

    if dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()


def barrier(w: World) -> None:
    if w.distributed:
        import torch.distributed as dist

        dist.barrier()


def any_rank(w: World, flag: bool) -> bool:
    """True on every rank when ``flag`` is true on any (one collective; e.g. a time limit)."""
    if not w.distributed:
        return bool(flag)
    import torch
    import torch.distributed as dist

    t = torch.tensor([1.0 if flag else 0.0])
    if dist.get_backend() == "nccl":
        t = t.cuda()
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def argv_of(parser, args, drop: Sequence[str] = ()) -> List[str]:
    """The command line that ``parser`` parses back into ``args`` (options in ``drop`` left out;
    options at their default omitted)."""
    import argparse

    out: List[str] = []
    for action in parser._actions:
        if not action.option_strings or action.dest in drop or isinstance(action, argparse._HelpAction):
            continue
        value = getattr(args, action.dest, None)
        if value is None or (value == action.default and not action.required):
            continue
        flag = action.option_strings[-1] if action.option_strings[-1].startswith("--") else action.option_strings[0]
        if isinstance(action, (argparse._StoreTrueAction, argparse._StoreConstAction)):
            if value == action.const:
                out.append(flag)
        else:
            out += [flag, str(value)]
    return out


def launch(n: int, argv: Sequence[str]) -> int:
    """Run ``nervecore <argv>`` as ``n`` torchrun ranks on this machine; their exit status."""
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={int(n)}",
           "-m", "nervecore", *argv]
    print(f"nervecore train: launching {n} ranks: torchrun --standalone --nproc_per_node {n} -m nervecore "
          + " ".join(argv), file=sys.stderr)
    return subprocess.call(cmd)
