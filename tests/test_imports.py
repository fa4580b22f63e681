"""The core stays framework-free: importing nervecore never imports torch or jax."""

from __future__ import annotations

import subprocess
import sys


def test_import_nervecore_does_not_import_frameworks():
    code = (
        "import sys, nervecore, nervecore.metrics, nervecore.grid, nervecore.refine, nervecore.fitting, nervecore.cli\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in {'torch', 'jax', 'jaxlib', 'tensorflow'})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"frameworks imported by the core: {out.stdout}"
