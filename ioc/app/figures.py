"""What every plot of :mod:`ioc.app.plots` shares: pyplot-free figures written as PNG atomically.

matplotlib (the ``plot`` extra) is imported only when a figure is made; :func:`figure` raises an
``ImportError`` naming the extra without it.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ioc.files import write_atomic
from ioc.types import Array

if TYPE_CHECKING:
    from matplotlib.figure import Figure

INSTALL_HINT = (
    'the plots need matplotlib, from the `plot` extra: pip install "ioc[plot]" (in a source '
    'checkout: pip install -e ".[plot]")'
)
DPI = 100
"""Resolution of the written PNG files (dots per inch of the figure sizes below)."""
LOG_RATIO = 1e3
"""Automatic log scale when all values are positive and span more than this ratio."""


def figure(**options) -> Figure:
    """A new pyplot-free figure; ImportError naming the extra without matplotlib."""
    try:
        from matplotlib.figure import Figure
    except ImportError as error:
        raise ImportError(INSTALL_HINT) from error
    return Figure(**options)


def check_path(path: str | os.PathLike) -> Path:
    """Checked once, before drawing: a ``.png`` file in an existing folder."""
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"path is a {type(path).__name__}; expected a str or os.PathLike")
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise ValueError(f"path {str(path)!r} has suffix {target.suffix!r}; expected '.png'")
    if not target.parent.is_dir():
        raise ValueError(f"path {str(path)!r}: folder {str(target.parent)!r} does not exist")
    return target


def save(fig: Figure, target: Path) -> None:
    """Renders to memory first, so a drawing error leaves no file, then writes atomically."""
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=DPI)
    write_atomic(target, lambda handle: handle.write(png.getvalue()))


def color(k: int) -> str:
    """Colour ``k`` of matplotlib's default cycle (ten colours, repeating)."""
    return f"C{k % 10}"


def wants_log(values: Array) -> bool:
    """Whether ``values`` are all positive and span more than :data:`LOG_RATIO`."""
    return bool(np.all(values > 0) and values.max() / values.min() > LOG_RATIO)
