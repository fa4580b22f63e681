"""Silence OpenCascade's C-level output on stdout (stdout is for results; the STEP reader and
writer print statistics there). One helper for the CAD reader and the CAD exporter."""

from __future__ import annotations

import os
import sys

__all__ = ["QuietStdout"]


class QuietStdout:
    """``with QuietStdout(): ...`` redirects file descriptor 1 to /dev/null and restores it."""

    def __enter__(self):
        try:
            sys.stdout.flush()
            self._fd = os.dup(1)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.close(devnull)
        except (OSError, ValueError):
            self._fd = None
        return self

    def __exit__(self, *exc):
        if self._fd is not None:
            os.dup2(self._fd, 1)
            os.close(self._fd)
        return False
