"""The CNC emulator's errors: what a user can act on, each naming where it comes from."""

from __future__ import annotations


class CncError(RuntimeError):
    """The emulator cannot go on: a bad limits file, a bus that cannot be opened, a node
    that does not answer or refuses its configuration."""


class ProgrammeError(CncError):
    """The part programme is outside the subset (docs/cnc.md) or outside the limits:
    names the file, the line and the word.  Raised before any motion."""

    def __init__(self, source: str, line: int, word: str, message: str):
        self.source, self.line, self.word = source, line, word
        where = f"{source}:{line}" if line else source
        super().__init__(f"{where}: {word}: {message}" if word else f"{where}: {message}")


class CncFault(CncError):
    """The programme was stopped while running (an EMCY, a drive in Fault, a silent node,
    an interrupt): the drives were quick-stopped and disabled.  summary is what run()
    wrote to cnc.json."""

    def __init__(self, cause: str, summary: dict | None = None):
        self.cause, self.summary = cause, summary or {}
        super().__init__(cause)
