"""User-facing errors: one line, naming the file and the problem; the CLI exits with code 2."""

from __future__ import annotations


class UserError(Exception):
    """Bad input the user can fix (missing path, malformed file, wrong layout)."""

    def __init__(self, message: str, path: object | None = None):
        self.path = path
        super().__init__(f"{path}: {message}" if path is not None else message)
