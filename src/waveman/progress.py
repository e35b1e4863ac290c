"""Progress bars and the ``-q/--quiet`` option shared by the subcommands that draw them.

A bar is drawn only when the caller asks for one *and* stderr is a terminal, so logs, pipes
and CI output never fill with carriage-return lines.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Iterable

from tqdm import tqdm

__all__ = ["add_quiet_argument", "bar", "drawing"]


def drawing(enabled: bool) -> bool:
    """Whether a bar would be drawn: ``enabled`` and stderr is a terminal."""
    isatty = getattr(sys.stderr, "isatty", None)
    return bool(enabled) and callable(isatty) and bool(isatty())


def bar(iterable: Iterable[Any] | None = None, enabled: bool = True, **tqdm_kwargs: Any) -> tqdm:
    """A tqdm bar over ``iterable`` (or a manual one with ``total=``), silent unless :func:`drawing`.

    Parameters
    ----------
    iterable
        What to iterate; ``None`` for a bar advanced with ``.update(n)``.
    enabled
        The caller's ``progress`` flag.
    **tqdm_kwargs
        Passed to :class:`tqdm.tqdm` (``desc``, ``unit``, ``total``, ``leave`` ...).

    A silent bar is a disabled tqdm: it iterates transparently and its ``update``,
    ``set_postfix`` and ``close`` do nothing.
    """
    tqdm_kwargs["disable"] = not drawing(enabled)
    return tqdm(iterable, **tqdm_kwargs)


def add_quiet_argument(parser: argparse.ArgumentParser) -> None:
    """``-q/--quiet``: no progress bars, and only warnings and errors are logged for this run."""
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress bars; log only warnings and errors")
