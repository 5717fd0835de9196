"""Optional progress bars: tqdm when it is installed, silence when it is not.

In a Jupyter notebook with ipywidgets (the ``notebook`` extra) a bar is tqdm's
widget, one line that updates in place; elsewhere it is tqdm's text bar on
stderr. A text bar written to a terminal refreshes as often as tqdm likes; one
written anywhere else (a redirected run, a log, a notebook without ipywidgets,
whose stored output keeps every refresh) refreshes at most every
``REDIRECTED_INTERVAL`` seconds, so it adds a few lines, not hundreds.
"""

from __future__ import annotations

import contextlib
import importlib.util
import sys

__all__ = ["progress_bar", "bar_class", "REDIRECTED_INTERVAL"]

#: Seconds between refreshes of a text bar whose stderr is not a terminal.
REDIRECTED_INTERVAL = 30.0


class _Silent:
    def update(self, n=1):
        pass


def bar_class() -> tuple[type, dict]:
    """The tqdm class to draw a bar with, and the keywords it needs.

    ``tqdm.auto``'s choice (the widget in a notebook frontend, else the text
    bar) where ipywidgets can be imported; else the text bar, which is what
    ``tqdm.auto`` would fall back to, without its "IProgress not found"
    warning. A text bar on a stderr that is not a terminal refreshes every
    ``REDIRECTED_INTERVAL`` seconds at most.

    Returns
    -------
    (type, dict)
        The class, and keywords for it (``mininterval`` for a redirected text bar).

    Raises
    ------
    ImportError
        When tqdm is not installed.
    """
    from tqdm.std import tqdm as text_bar

    if importlib.util.find_spec("ipywidgets") is not None:
        from tqdm.auto import tqdm as bar
        from tqdm.notebook import tqdm_notebook

        if issubclass(bar, tqdm_notebook):
            return bar, {}
    return text_bar, {} if _is_terminal(sys.stderr) else {"mininterval": REDIRECTED_INTERVAL}


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


@contextlib.contextmanager
def progress_bar(total: float, desc: str, enabled: bool, unit: str = "step", initial: float = 0):
    """A tqdm bar with the elapsed and remaining time (see :func:`bar_class`), or a
    silent stand-in when ``enabled`` is false or tqdm is missing; ``initial`` is the
    work already done (a resumed run)."""
    if enabled:
        try:
            bar, options = bar_class()
        except ImportError:
            enabled = False
    if not enabled:
        yield _Silent()
        return
    with bar(total=total, initial=initial, desc=desc, unit=unit, unit_scale=True, leave=False,
             dynamic_ncols=True, **options) as shown:
        yield shown
