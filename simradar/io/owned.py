"""Outputs a command may write: never an input, never a file the user made.

A command's single-file outputs carry a fingerprint saying which command wrote them (``"written_by"`` in a JSON
document, a PNG ``tEXt`` chunk ``Software``); an existing file without it is the user's and is not written over.
An output that is an input, lies inside an input folder or holds an input is refused before any work.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Iterable
from pathlib import Path

from simradar.errors import UserError

__all__ = ["FINGERPRINT_KEY", "check_own_file", "check_own_files", "png_fingerprint", "refuse_input_overlap",
           "with_md_fingerprint", "with_png_fingerprint", "written_by"]

#: The key of a JSON output naming the command that wrote it.
FINGERPRINT_KEY = "written_by"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_SOFTWARE = b"Software"


def refuse_input_overlap(output: str | Path, inputs: Iterable[str | Path | None], option: str,
                         may_hold_inputs: bool = False) -> None:
    """UserError (one line naming ``option``) when ``output`` is one of ``inputs``, lies inside an input folder, or
    (unless ``may_hold_inputs``: outputs written next to input files) is a folder holding an input (paths compared
    after resolving links)."""
    out = Path(output).resolve()
    for raw in inputs:
        if raw is None:
            continue
        inp = Path(raw).resolve()
        if out == inp:
            raise UserError(f"{option} {output} is an input of this command: choose another path")
        if inp.is_dir() and inp in out.parents:
            raise UserError(f"{option} {output} lies inside the input {raw}: choose a path outside it")
        if not may_hold_inputs and out in inp.parents:
            raise UserError(f"{option} {output} holds the input {raw}: choose another path")


def png_fingerprint(data: bytes) -> str | None:
    """The ``Software`` text of a PNG's ``tEXt`` chunks (None when it has none or is not a PNG)."""
    if not data.startswith(_PNG_MAGIC):
        return None
    pos = len(_PNG_MAGIC)
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b"tEXt" and body.startswith(_SOFTWARE + b"\x00"):
            return body[len(_SOFTWARE) + 1:].decode("latin-1")
        if kind == b"IEND":
            return None
        pos += 12 + length
    return None


def with_png_fingerprint(data: bytes, tool: str) -> bytes:
    """The PNG ``data`` with a ``tEXt`` chunk ``Software = tool`` after its header chunk (pixels unchanged)."""
    if not data.startswith(_PNG_MAGIC):
        raise ValueError("not a PNG")
    ihdr_end = len(_PNG_MAGIC) + 12 + struct.unpack(">I", data[8:12])[0]
    body = _SOFTWARE + b"\x00" + tool.encode("latin-1")
    chunk = struct.pack(">I", len(body)) + b"tEXt" + body + struct.pack(">I", zlib.crc32(b"tEXt" + body))
    return data[:ihdr_end] + chunk + data[ihdr_end:]


def with_md_fingerprint(text: str, tool: str) -> str:
    """Markdown ``text`` with a first line ``<!-- written_by: tool -->`` (invisible when rendered)."""
    return f"<!-- {FINGERPRINT_KEY}: {tool} -->\n{text}"


def written_by(path: str | Path) -> str | None:
    """The command that wrote ``path`` by its fingerprint (None when it carries none or cannot be read)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError:
        return None
    if data.startswith(_PNG_MAGIC):
        return png_fingerprint(data)
    head = f"<!-- {FINGERPRINT_KEY}: ".encode()
    if data.startswith(head):
        return data[len(head):data.find(b" -->")].decode("utf-8", "replace")
    try:
        doc = json.loads(data)
    except (UnicodeDecodeError, ValueError):
        return None
    return doc.get(FINGERPRINT_KEY) if isinstance(doc, dict) and isinstance(doc.get(FINGERPRINT_KEY), str) else None


def check_own_file(path: str | Path, option: str, tool: str) -> None:
    """UserError (one line naming ``option``) when ``path`` exists and is not a file ``tool`` wrote (a folder, or a
    file without ``tool``'s fingerprint): the user's file is not written over."""
    p = Path(path)
    if p.is_dir():
        raise UserError("is a directory, expected a file path", path)
    if p.exists() and written_by(p) != tool:
        raise UserError(f"{option} {path} exists and was not written by {tool}: it is not overwritten "
                        f"(choose another path, or remove it)")


def check_own_files(paths: Iterable[str | Path], option: str, tool: str) -> None:
    """:func:`check_own_file` for every path (before the first is written)."""
    for path in paths:
        check_own_file(path, option, tool)
