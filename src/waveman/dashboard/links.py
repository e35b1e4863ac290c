"""The radar link as the page's header shows it: up or down, lost frames, reconnects.

A source may report its own link as ``source.link`` (the ``ti:`` source does, with
:class:`waveman.io.ti_board.LinkState`), as an object with attributes or a dict, or a method
returning one::

    state: "up" / "down" / "connecting"   (or up: bool)
    lost_frames: int                      (or frames_lost, lost)
    reconnects: int
    error: str                            (or last_error; why it is down)

A source without one (``sim:``, ``replay:``, ``mhomeges:``) is up while its frames arrive.
"""

from __future__ import annotations

import math
from typing import Any

#: A source without a link of its own is "down" after this many frame periods without a frame
#: (and at least :data:`MIN_STALE_S`).
STALE_PERIODS = 10
MIN_STALE_S = 1.0


def _field(link: Any, *names: str) -> Any:
    for name in names:
        value = link.get(name) if isinstance(link, dict) else getattr(link, name, None)
        if value is not None:
            return value
    return None


def _count(value: Any) -> int | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return int(value)


#: The link states a source may report.
LINK_STATES = ("up", "down", "connecting")


def read_source_link(source: Any) -> dict | None:
    """The source's own link report as ``{"state", "lost_frames", "reconnects", "error"}``, or
    None when it has none (or one this reader does not understand)."""
    link = getattr(source, "link", None)
    if callable(link):
        link = link()
    if link is None:
        return None
    up = _field(link, "up")
    if isinstance(up, bool):
        state = "up" if up else "down"
    else:
        state = _field(link, "state")
        state = getattr(state, "value", state)  # an Enum
        state = state.lower() if isinstance(state, str) else None
        if state not in LINK_STATES:
            return None
    error = _field(link, "error", "last_error")
    return {"state": state, "lost_frames": _count(_field(link, "lost_frames", "frames_lost", "lost")),
            "reconnects": _count(_field(link, "reconnects")), "error": None if error is None else str(error)}


def radar_link(source: Any, frames: int, last_frame_age_s: float | None, ended: bool, error: str | None,
               frame_period_s: float) -> dict:
    """The radar link for the page.

    Parameters
    ----------
    source
        The frame source (its ``link``, when it has one, is read; a failing read counts as none).
    frames, last_frame_age_s
        Frames received so far and seconds since the last one (None before the first).
    ended, error
        Whether the source's stream has ended, and the error it ended with.
    frame_period_s
        The source's frame period (sets when a silent source without a link counts as down).

    Returns
    -------
    dict
        ``state`` ("up", "down", "waiting" before the first frame or "connecting" as the source
        reports it, "ended"), ``reported`` (from
        the source's own link), ``lost_frames``, ``reconnects``, ``age_s``, ``frames``, ``detail``.
    """
    note = ""
    try:
        own = read_source_link(source)
    except Exception as exc:  # a display aid: a broken link report must not stop the page
        own, note = None, f"link report unreadable: {type(exc).__name__}: {exc}"
    out = {"reported": own is not None, "lost_frames": own["lost_frames"] if own else None,
           "reconnects": own["reconnects"] if own else None, "age_s": last_frame_age_s, "frames": frames}
    if ended:
        return {**out, "state": "down" if error else "ended", "detail": error or "the stream ended"}
    if own is not None:
        return {**out, "state": own["state"], "detail": own["error"] or ""}
    stale_s = max(MIN_STALE_S, STALE_PERIODS * frame_period_s)
    if last_frame_age_s is None:
        return {**out, "state": "waiting", "detail": note or "no frame yet"}
    if last_frame_age_s > stale_s:
        return {**out, "state": "down", "detail": note or f"no frame for {last_frame_age_s:.1f} s"}
    return {**out, "state": "up", "detail": note}
