"""The tune's progress bar: steps done, the best loss so far (over every step and restart: it never rises)
and the loss of the latest step (the lowest over its restarts: it may rise, e.g. when adam overshoots)."""
from __future__ import annotations

import sys

import numpy as np


class LossTracker:
    """The best finite loss so far and the latest step's, from the losses of each step's restarts."""

    def __init__(self):
        self.best = np.inf
        self.current = np.nan

    def update(self, losses) -> None:
        losses = np.asarray(losses, float)
        finite = losses[np.isfinite(losses)]
        self.current = float(finite.min()) if finite.size else np.nan
        if finite.size:
            self.best = min(self.best, self.current)

    def text(self) -> str:
        best = f"{self.best:.4g}" if np.isfinite(self.best) else "none finite"
        current = f"{self.current:.4g}" if np.isfinite(self.current) else "non-finite"
        return f"best loss {best}, this step {current}"


class LossBar:
    """A tqdm bar of the steps with the LossTracker's text; silent when disabled."""

    def __init__(self, enabled: bool, total: int, desc: str):
        self.tracker = LossTracker()
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="step", file=sys.stderr, dynamic_ncols=True)

    def update(self, losses) -> None:
        self.tracker.update(losses)
        if self.bar is not None:
            self.bar.set_postfix_str(self.tracker.text(), refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
