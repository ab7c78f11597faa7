"""The one jinja environment and the one writer of every renderer (derive, fixed point,
firmware config, PIL harness): outputs are replaced atomically, or compared instead of
written (``--check``), so a folder is never half-written and a regeneration that changes
nothing touches nothing."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import jinja2


def environment(template_dir: str | Path, **filters) -> jinja2.Environment:
    """Strict jinja environment for C and text templates (undefined names are errors)."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(template_dir)),
                             undefined=jinja2.StrictUndefined, trim_blocks=True,
                             lstrip_blocks=True, keep_trailing_newline=True,
                             autoescape=False)
    env.filters.update(filters)
    return env


def write_bytes(path: str | Path, data: bytes) -> bool:
    """Write one file atomically (temp file + rename), only if its content changes;
    True if it was written. The folder must exist: a missing one is the caller's error."""
    path = Path(path)
    if path.is_file() and path.read_bytes() == data:
        return False
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return True


def write_text(path: str | Path, text: str) -> bool:
    """write_bytes of UTF-8 text."""
    return write_bytes(path, text.encode("utf-8"))


def command_for(tool: str, robot_path, root: Path) -> str:
    """The command named in a generated file's preamble: the robot file relative to the
    checkout `root` (its name alone outside it), so the text does not depend on --out or
    on the current folder and generated/ stays reproducible."""
    p = Path(robot_path).resolve()
    try:
        shown = p.relative_to(root).as_posix()
    except ValueError:
        shown = p.name
    return f"python -m {tool} {shown}"


def write_dir(files: dict[str, str], out: str | Path) -> None:
    """Write `files` as the whole content of `out`, atomically (stale files vanish)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for name, text in files.items():
            (tmp / name).write_text(text, encoding="utf-8")
        os.chmod(tmp, 0o755)
        old = None
        if out.exists():
            old = out.with_name(f".{out.name}.old.{os.getpid()}")
            os.replace(out, old)
        os.replace(tmp, out)
        if old is not None:
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def diff_dir(files: dict[str, str], out: str | Path) -> str | None:
    """None if `out` holds exactly `files`, else a one-line description of a difference."""
    out = Path(out)
    if not out.is_dir():
        return f"{out}: missing"
    have = {p.name for p in out.iterdir() if p.is_file()}
    for name in sorted(set(files) | have):
        if name not in have:
            return f"{out / name}: missing"
        if name not in files:
            return f"{out / name}: stale file (not generated any more)"
        if (out / name).read_text(encoding="utf-8") != files[name]:
            return f"{out / name}: differs from a fresh generation"
    return None
