"""Drawing helpers shared by the figures of :mod:`dcsjax.plots`."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np

from dcsjax.plots.selection import is_numeric
from dcsjax.validation import ConfigError


def new_ax(ax, figsize=(6.4, 4.2)):
    if ax is None:
        _, ax = plt.subplots(figsize=figsize, layout="constrained")
    return ax


def auto_log(values: np.ndarray, log: bool | None, what: str, decades: float = 1.0) -> bool:
    values = np.asarray(values)
    if not is_numeric(values):
        if log:
            raise ConfigError(f"log=True: {what} is categorical")
        return False
    v = values[np.isfinite(values.astype(float))].astype(float)
    positive = v.size > 0 and bool(np.all(v > 0))
    if log is None:
        return positive and v.max() / v.min() >= 10.0**decades * (1 - 1e-9)
    if log and not positive:
        raise ConfigError(f"log=True: {what} has values <= 0")
    return bool(log)


def pooled_note(pooled: Sequence[str]) -> str:
    return f" (pooled over {', '.join(pooled)})" if pooled else ""
