"""What ``wmr`` writes: output files checked before a run and written whole or not at all,
CSV and JSON bytes (JSON without NaN), the paper-style figure (progress: ``cli.progress``)."""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path as FilePath
from typing import Any

from wmr_control.analysis.series import write_csv
from wmr_control.cli.args import CliError

# Output files: checked before the run, written whole or not at all --------------------------

def check_outputs(*paths: str | None) -> None:
    """Refuse output paths that cannot be written, and two outputs on one file (each would
    overwrite the other), before anything runs."""
    seen: dict[str, str] = {}
    for path in paths:
        if path is None:
            continue
        target = FilePath(path)
        if path and not (target.exists() and not target.is_file()):  # a device takes both
            key = os.path.realpath(target)
            if key in seen:
                raise CliError(f"{path}: two outputs on one file ({seen[key]} and {path}): "
                               "each would overwrite the other")
            seen[key] = path
    for path in paths:
        if path is None:
            continue
        target = FilePath(path)
        if not path or target.is_dir():
            raise CliError(f"{path}: is a directory, not a file to write")
        parent = target.parent
        if not parent.is_dir():
            raise CliError(f"{path}: no such directory {str(parent)!r}")


def write_output(path: str, data: bytes) -> None:
    """Write ``data`` to exactly ``path``: a regular file is replaced atomically (a temporary
    file in the same directory, then a rename), so a failed write leaves the old file or none;
    a device or FIFO (``/dev/stdout``) is written in place. Errors name the path."""
    target = FilePath(path)
    try:
        if target.exists() and not target.is_file():
            if target.is_dir():
                raise CliError(f"{path}: is a directory, not a file to write")
            with open(target, "wb") as f:
                f.write(data)
            return
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)
    except OSError as exc:
        raise CliError(f"{path}: {exc.strerror or exc}") from None


class NamedStream(io.TextIOWrapper):
    """A text file written as it goes (a sweep's CSV, row by row) whose write errors name it:
    a failed write's OSError has no file name (``wmr: error: : No space left on device``)."""

    def __init__(self, path: str) -> None:
        self.path = path
        super().__init__(open(path, "wb"), newline="", write_through=True)

    def _named(self, exc: OSError) -> OSError:
        return OSError(exc.errno, exc.strerror, self.path)

    def write(self, text: str) -> int:
        try:
            return super().write(text)
        except OSError as exc:
            raise self._named(exc) from None

    def flush(self) -> None:
        try:
            super().flush()
        except OSError as exc:
            raise self._named(exc) from None

    def close(self) -> None:
        try:
            super().close()
        except OSError as exc:
            raise self._named(exc) from None


def csv_bytes(series: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    write_csv(buf, series)  # type: ignore[arg-type]  # numpy.savetxt takes a binary file
    return buf.getvalue()


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float as ``None`` (JSON has no NaN or Infinity)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def json_bytes(doc: dict[str, Any]) -> bytes:
    return (json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n").encode()


PLOT_FORMATS = ("png", "pdf", "svg", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


def write_plot(path: str, series: Any, polyline: Any, title: str) -> None:
    """The figure written to exactly ``path`` (PNG unless its suffix names another format)."""
    import matplotlib

    from wmr_control.analysis.plots import plot_run

    suffix = FilePath(path).suffix.lower().lstrip(".")
    fmt = suffix if suffix in PLOT_FORMATS else "png"
    buf = io.BytesIO()
    with matplotlib.rc_context({"savefig.format": fmt}):
        plot_run(series, polyline, buf, title)
    write_output(path, buf.getvalue())
    print(f"plot written to {path}")
