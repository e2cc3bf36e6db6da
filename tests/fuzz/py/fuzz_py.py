"""What the Python fuzz targets share (tests/fuzz/README.md): the checks of a refusal's
message, and the command line -- atheris (libFuzzer for Python, coverage-guided) with
libFuzzer's options, or --replay FILE|DIR... to run inputs once each without it."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path


def check_message(msg: str, path: str) -> None:
    """A refusal or warning names the file and cannot drive a terminal (identify prints
    them: no escape or other control characters, identify.shown's rule)."""
    if path not in msg:
        raise AssertionError(f"message does not name the file: {msg!r}")
    bad = [c for c in msg if not c.isprintable() and c != "\n"]
    if bad:
        raise AssertionError(f"message holds unprintable characters {bad[:5]!r}: {msg!r}")


def replay(test_one, args: list[str]) -> int:
    files: list[Path] = []
    for a in args:
        p = Path(a)
        files += sorted(f for f in p.iterdir() if f.is_file()) if p.is_dir() else [p]
    for f in files:
        print(f"replay: {f}", file=sys.stderr)
        test_one(f.read_bytes())
    print(f"replay: {len(files)} inputs run, none failed")
    return 0 if files else 1


def main(test_one, modules: list[str]) -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--replay":
        sys.exit(replay(test_one, sys.argv[2:]))
    import atheris
    with atheris.instrument_imports(include=["grindtools"]):
        for m in modules:
            importlib.import_module(m)
    atheris.Setup(sys.argv, test_one)
    atheris.Fuzz()
