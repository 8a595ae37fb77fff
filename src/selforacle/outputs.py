"""Up-front checks of a command's inputs and outputs, so that no command destroys its own input or fails only
after the work is done (because an output cannot be written).

Every command calls `check_outputs` with what it reads and what it will write before it does any work: an
output that is an input file, lies inside an input recording folder, or is another output of the same command
is refused; so is one whose folder cannot be created or whose name (with the temporary suffix of the atomic
write, see `selforacle.fileio.replacing`) is too long.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from selforacle.errors import DataError
from selforacle.fileio import TEMP_OVERHEAD, temp_prefix

#: Fallbacks where the file system does not say (Linux's values).
NAME_MAX = 255
PATH_MAX = 4096

PathLike = str | os.PathLike


def _absolute(path: PathLike) -> Path:
    """`path` made absolute with symbolic links resolved as far as the path exists (never raises for long paths)."""
    try:
        return Path(os.path.realpath(os.path.abspath(os.fspath(path))))
    except (OSError, ValueError):
        return Path(os.path.abspath(os.fspath(path)))


def _exists(path: Path) -> bool:
    try:
        os.lstat(path)
    except (OSError, ValueError):
        return False
    return True


def _is_dir(path: Path) -> bool:
    try:
        return os.path.isdir(path)
    except (OSError, ValueError):
        return False


def _limits(folder: Path) -> tuple[int, int]:
    try:
        return os.pathconf(folder, "PC_NAME_MAX"), os.pathconf(folder, "PC_PATH_MAX")
    except (OSError, ValueError, AttributeError):
        return NAME_MAX, PATH_MAX


def check_writable(path: PathLike, *, what: str, folder: bool = False) -> Path:
    """Check that `path` (a file, or a folder with `folder`) can be created: parents creatable, names not too long.

    Returns the absolute path; DataError naming `what` (e.g. "--out") otherwise.
    """
    target = _absolute(path)
    ancestor = target.parent
    while not _exists(ancestor) and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not _is_dir(ancestor):
        raise DataError(f"{what} {path}: cannot create a folder under {ancestor}: it is a file")
    name_max, path_max = _limits(ancestor)
    if len(os.fsencode(target)) + (0 if folder else TEMP_OVERHEAD) >= path_max:
        raise DataError(f"{what} {path}: the path is too long ({len(os.fsencode(target))} bytes, at most "
                        f"{path_max - 1 - (0 if folder else TEMP_OVERHEAD)})")
    for part in target.relative_to(ancestor).parts:
        if len(os.fsencode(part)) > name_max:
            raise DataError(f"{what} {path}: the name {part[:40]!r}... is too long ({len(os.fsencode(part))} bytes, "
                            f"at most {name_max})")
    if not folder and len(os.fsencode(temp_prefix(target.name))) + TEMP_OVERHEAD + 4 > name_max:
        raise DataError(f"{what} {path}: the name is too long for its temporary file")
    if _exists(target):
        if folder and not _is_dir(target):
            raise DataError(f"{what} {path} is a file, not a folder")
        if not folder and _is_dir(target):
            raise DataError(f"{what} {path} is a folder, not a file")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise DataError(f"{what} {path}: no permission to write in {ancestor}")
    return target


def existing_folders(dirs: Iterable[PathLike], what: str = "recording folder") -> list[Path]:
    """The folders as Paths; DataError for one that is missing (or whose name is too long to exist) or repeated."""
    paths = [Path(d) for d in dirs]
    seen: set[Path] = set()
    for p in paths:
        shown = str(p) if len(str(p)) <= 200 else str(p)[:200] + "..."
        if not _is_dir(p):
            raise DataError(f"{what} not found: {shown}")
        if _absolute(p) in seen:
            raise DataError(f"{what} {shown} is given twice")
        seen.add(_absolute(p))
    return paths


def _same(a: Path, b: Path) -> bool:
    if a == b:
        return True
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return False


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def check_outputs(
    outputs: Mapping[str, PathLike | None],
    *,
    inputs: Mapping[str, PathLike | None] | None = None,
    recordings: Iterable[PathLike] = (),
    folders: Mapping[str, PathLike | None] | None = None,
) -> dict[str, Path]:
    """Refuse, before any work, outputs that would destroy an input or cannot be written.

    `outputs` and `folders` map an option name (e.g. "--out") to the file or folder it writes (None: not given);
    `inputs` maps option names to the files read (those that do not exist are ignored), `recordings` lists the input recording folders. An output
    file may not be an input file, lie inside an input recording, or be another output; an output folder may not
    be an input file, be, contain or lie inside an input recording, or hold another output. Returns the absolute
    output paths by option name.
    """
    ins = {name: _absolute(p) for name, p in (inputs or {}).items() if p is not None and _exists(Path(p))}
    recs = [_absolute(r) for r in recordings]
    folder_names = set(folders or {})
    checked: dict[str, Path] = {}
    for name, path in [*(outputs or {}).items(), *((folders or {}).items())]:
        if path is None:
            continue
        is_folder = name in folder_names
        target = check_writable(path, what=name, folder=is_folder)
        for in_name, source in ins.items():
            if _same(target, source):
                raise DataError(f"{name} {path} would overwrite the input {in_name} {source}: choose another path")
        for rec in recs:
            if _inside(target, rec) or (is_folder and _inside(rec, target)):
                raise DataError(f"{name} {path} lies in the input recording {rec}: write it elsewhere")
        for other, seen in checked.items():
            if _same(target, seen) or (is_folder and _inside(seen, target)) or (other in folder_names
                                                                                and _inside(target, seen)):
                raise DataError(f"{name} {path} is also the output {other}: give each output its own path")
        checked[name] = target
    return checked
