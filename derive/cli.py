"""The exit-code convention of the derive CLIs and the early check of the output folder.

0 success; 1 an unexpected internal error (one line that says so), or --check found a
difference; 2 bad input of any kind (robot file, value, flag, a path that cannot be read
or written); 3 a failed symbolic check. docs/exit-codes.md documents it for users.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Callable

from .checks import DerivationError
from .robot import RobotFileError

OK, INTERNAL, BAD_INPUT, CHECK_FAILED = 0, 1, 2, 3


class OutputError(OSError):
    """The output folder cannot be created or written; the message is one line."""


def probe_output_dir(out: Path) -> Path:
    """Check before any long work that `out` can be created and written; return the
    existing folder (out itself, or its nearest existing ancestor) that was written to.

    A permission check (os.access) can be wrong (root, read-only mounts, ACLs), so this
    creates and removes a temporary folder there instead: nothing is left behind.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: cannot write: exists and is not a folder")
    base = out if out.exists() else next(p for p in out.parents if p.exists())
    if not base.is_dir():
        raise OutputError(f"{out}: cannot create: {base} is not a folder")
    try:
        with tempfile.TemporaryDirectory(prefix=".probe-", dir=base):
            pass
    except OSError as e:
        raise OutputError(f"{out}: cannot write in {base}: {e.strerror or e}") from None
    return base


def staging_dir(out: Path) -> Path:
    """Where to build before moving into `out` (same file system): its parent, or `out`
    itself when only that is writable. Raises OutputError (before any long work) if
    neither can be written."""
    out = Path(out)
    base = probe_output_dir(out)
    if base != out:
        return base
    try:
        return probe_output_dir(out.parent)
    except OutputError:
        return out


def one_line(e: BaseException) -> str:
    """The first line of an exception's message (messages here are meant to be one line)."""
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


def run(prog: str, body: Callable[[], int]) -> int:
    """Run a CLI body and turn its exceptions into one stderr line and an exit code."""
    try:
        return body()
    except (RobotFileError, OutputError) as e:
        print(f"{prog}: {one_line(e)}", file=sys.stderr)
        return BAD_INPUT
    except DerivationError as e:
        print(f"{prog}: symbolic check failed: {one_line(e)}", file=sys.stderr)
        return CHECK_FAILED
    except Exception as e:  # noqa: BLE001 -- the one place where a bug becomes one line
        print(f"{prog}: internal error (a bug; please report it with the input): "
              f"{type(e).__name__}: {one_line(e)}", file=sys.stderr)
        return INTERNAL
