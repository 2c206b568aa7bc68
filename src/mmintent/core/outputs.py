"""Writing outputs without losing work: ``--out`` folders that are checked before any input is
read, files and folders that appear whole or not at all, and clean-ups that touch only what
the command itself wrote.

- ``check_out_dir``: an ``--out`` folder must be missing, empty, or hold only the files this
  command writes (its own earlier output); anything else needs ``--force``. A path that is a
  file is refused. Called first, so nothing is read or trained for an output that cannot be
  written.
- ``write_text_atomic``: a file is written to a temporary sibling, flushed, then renamed over
  its name; a reader (or a kill) never sees half a file.
- ``replace_folder``: a folder is built under a temporary sibling name and renamed into place,
  so a folder at its name is complete: its completion mark is its name.
- ``remove_owned``: remove only the named entries a command wrote, never a user's file beside
  them.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

from mmintent.core.errors import MmintentError

PARTIAL = ".partial-"  # infix of the temporary siblings of folders being written
FILE_MODE = 0o644  # written files are readable by a service running as another user


def check_out_dir(out_dir: Path, owned: Iterable[str], what: str, force: bool = False) -> None:
    """Refuse ``out_dir`` as ``what``'s output folder unless it is missing, empty, holds only
    entries named in ``owned`` (this command's own earlier output, or its temporary files),
    or ``force`` is set. MmintentError naming a few of the foreign entries otherwise."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise MmintentError(f"--out {out_dir}: is a file, expected a folder for {what}")
    if force or not out_dir.exists():
        return
    owned = set(owned)
    foreign = sorted(entry.name for entry in out_dir.iterdir()
                     if entry.name not in owned and PARTIAL not in entry.name
                     and not entry.name.endswith(".tmp"))
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3
                                          else "")
        raise MmintentError(
            f"--out {out_dir}: holds files that {what} did not write ({shown}); choose an "
            f"empty or new folder, or give --force to write into it anyway")


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                             suffix=".tmp")
    try:
        with os.fdopen(descriptor, "w", encoding="utf-8") as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(temporary, FILE_MODE)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def partial_folder(final: Path) -> Path:
    """A new, empty temporary sibling of ``final`` to build it in."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}{PARTIAL}"))


def replace_folder(partial: Path, final: Path, owned: Iterable[str] | None = None) -> None:
    """Move the finished folder ``partial`` to ``final``. An existing ``final`` is replaced;
    with ``owned``, entries of the old folder not in ``owned`` (a user's files) are moved into
    the new one first, so nothing of theirs is lost."""
    partial, final = Path(partial), Path(final)
    for entry in sorted(partial.rglob("*")):
        if entry.is_file():
            os.chmod(entry, FILE_MODE)
    os.chmod(partial, 0o755)
    if not final.exists():
        os.replace(partial, final)
        return
    if owned is not None:
        owned = set(owned)
        for entry in final.iterdir():
            if entry.name not in owned and not (partial / entry.name).exists():
                os.replace(entry, partial / entry.name)
    retired = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}{PARTIAL}old-"))
    os.replace(final, retired / final.name)
    os.replace(partial, final)
    shutil.rmtree(retired, ignore_errors=True)


def remove_owned(folder: Path, owned: Iterable[str]) -> None:
    """Remove the entries named in ``owned`` from ``folder`` (and temporary leftovers), and
    nothing else."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    owned = set(owned)
    for entry in folder.iterdir():
        if entry.name in owned or PARTIAL in entry.name:
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
