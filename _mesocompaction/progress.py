"""Optional progress bars: tqdm when it is installed, silence when it is not."""

from __future__ import annotations

import contextlib


class _Silent:
    def update(self, n=1):
        pass


@contextlib.contextmanager
def progress_bar(total: float, desc: str, enabled: bool, unit: str = "step", initial: float = 0):
    """A tqdm bar with the elapsed and remaining time (the notebook widget in Jupyter), or a
    silent stand-in; ``initial`` is the work already done (a resumed run)."""
    if enabled:
        try:
            from tqdm.auto import tqdm
        except ImportError:
            enabled = False
    if not enabled:
        yield _Silent()
        return
    with tqdm(total=total, initial=initial, desc=desc, unit=unit, unit_scale=True, leave=False,
              dynamic_ncols=True) as bar:
        yield bar
