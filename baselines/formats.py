"""The header every file the baselines write carries, checked once: a format name and a
version (demonstration files, training checkpoints)."""

from __future__ import annotations


def check_header(header, path, fmt: str, version: int, what: str,
                 error: type[Exception] = ValueError) -> None:
    """Raise ``error`` naming ``path`` unless ``header`` is a dict of format ``fmt`` and
    ``format_version`` ``version``; ``what`` names the kind of file in the message."""
    if not isinstance(header, dict) or header.get("format") != fmt:
        raise error(f"{str(path)!r} is not an ffire {what} (its format is not '{fmt}')")
    if header.get("format_version") != version:
        raise error(f"{str(path)!r}: {what} format version {header.get('format_version')!r}, "
                    f"this code reads {version}")
