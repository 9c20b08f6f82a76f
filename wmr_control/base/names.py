"""ROS naming rules, as rcl applies them: namespaces and frame ids (tokens of letters, digits
and underscores), checked before a name reaches a node."""

from __future__ import annotations

import re

from wmr_control.base.spec import short_repr

_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
SECTION_TOKEN = re.compile(r"(?:[A-Za-z_][A-Za-z0-9_]*|\*\*?)\Z")


def namespace_problem(namespace: str) -> str | None:
    """Why ``namespace`` is not a valid ROS namespace (rcl's rules: tokens of letters, digits
    and underscores, not starting with a digit, separated by single ``/``), or None. ``""``
    and ``"/"`` are the root; a relative name gets a leading ``/``."""
    if namespace in ("", "/"):
        return None
    if len(namespace) > 200:  # rcl allows 245; the graph's topic names need the rest
        return f"namespace is longer than 200 characters ({len(namespace)})"
    body = namespace[1:] if namespace.startswith("/") else namespace
    for token in body.split("/"):
        if not token:
            return f"invalid namespace {short_repr(namespace)}: empty name between '/'"
        if not _NAME_TOKEN.match(token):
            which = "" if token == namespace else f" (in {short_repr(namespace)})"
            return (f"invalid namespace {short_repr(token)}{which}: a name is letters, digits "
                    "and '_', not starting with a digit")
    return None


_FRAME_TOKEN = re.compile(r"[A-Za-z0-9_.-]+\Z")


def frame_id_problem(frame: str, prefix: bool = False) -> str | None:
    """Why ``frame`` is not a tf2 frame id (names of letters, digits, ``_``, ``-`` and ``.``
    separated by single ``/``; no leading ``/``, as tf2 wants), or None. ``prefix``: a frame
    prefix, which may also be ``""`` (none) or ``"~"`` (the namespace), and may have one ``/``
    at each end (``/robot1/``, as a namespace is written)."""
    if prefix:
        if frame in ("", "~"):
            return None
        body = frame[1:] if frame.startswith("/") else frame
        body = body[:-1] if body.endswith("/") else body
    else:
        body = frame
    if len(frame) > 200:
        return f"frame id is longer than 200 characters ({len(frame)})"
    if not body:
        return "empty frame id"
    tokens = body.split("/")
    if not all(tokens):
        return f"invalid frame id {short_repr(frame)}: empty name between '/'"
    bad = next((t for t in tokens if not _FRAME_TOKEN.match(t)), None)
    if bad is not None:
        return (f"invalid frame id {short_repr(frame)}: a name is letters, digits, '_', '-' "
                "and '.'")
    return None
