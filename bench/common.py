"""What the benchmark scripts share: the machine they ran on, markdown tables, optional plots."""

from __future__ import annotations

import platform
from pathlib import Path

DOCS_IMG = Path(__file__).resolve().parent.parent / "docs" / "img"


def machine() -> str:
    """One line: CPU, cores, Python, numpy, python-can, canopen."""
    import can
    import canopen
    import numpy

    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {numpy.__version__}, "
        f"python-can {can.__version__}, canopen {canopen.__version__}"
    )


def table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def pyplot():
    """matplotlib's pyplot with a file backend, or None when the ``plots`` extra is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    DOCS_IMG.mkdir(parents=True, exist_ok=True)
    return plt
