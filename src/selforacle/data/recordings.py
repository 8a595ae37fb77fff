"""Udacity-format recordings: a folder with `driving_log.csv` and `IMG/`, read and written.

The reader copes with what the real simulator writes (no header, absolute Windows paths, spaces after commas,
numbers like ``7.890798E-05``, missing side images); the writer produces the same format with a header and the
project's own columns, one row flushed per frame so an interrupted run leaves a valid CSV.
"""

from __future__ import annotations

import csv
import io
import os
import shutil
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from selforacle.errors import DataError
from selforacle.fileio import atomic_write_bytes
from selforacle.jpeg import decode_jpeg, encode_jpeg, jpeg_bytes  # noqa: F401  (encode_jpeg: its old home)

#: The seven columns every Udacity recording starts with.
UDACITY_COLUMNS: tuple[str, ...] = ("center", "left", "right", "steering", "throttle", "brake", "speed")
#: Columns the embedded simulator adds after the Udacity ones.
SIM_COLUMNS: tuple[str, ...] = (
    "frame", "time_s", "track", "lap", "direction", "condition", "intensity", "daylight",
    "crashed", "obe", "misbehaviour", "cte",
)
#: Columns a live monitor adds.
MONITOR_COLUMNS: tuple[str, ...] = ("loss", "score", "alarm", "healing")
LOG_NAME = "driving_log.csv"
IMAGE_DIR = "IMG"
NUMERIC_COLUMNS = ("steering", "throttle", "brake", "speed")
#: How a recording writes a float (six significant digits, as the Udacity simulator's log does).
FLOAT_FORMAT = ".6g"


def as_recorded(value: float) -> float:
    """`value` as a recording writes and reads it back (`FLOAT_FORMAT`): what an online monitor that reads the
    telemetry must see so that it scores as the recording is scored offline."""
    return float(f"{float(value):{FLOAT_FORMAT}}")


def command_as_logged(steering: float, throttle: float, brake: float) -> dict[str, float]:
    """A driving command as a recording logs it: throttle >= 0, as the Udacity simulator writes it (a negative
    throttle brakes). The recorders write it and the forecaster's online telemetry reads it, so both agree."""
    return {"steering": float(steering), "throttle": float(max(float(throttle), 0.0)), "brake": float(brake)}


#: (height, width) of the simulator's camera frames; other sizes are resized by the preprocessing (and reported).
CAMERA_SIZE = (160, 320)


@dataclass
class LoadReport:
    """What happened while decoding frames: how many loaded and which were skipped (row, file, reason)."""

    loaded: int = 0
    skipped: list[tuple[int, str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        text = f"{self.loaded} frames loaded"
        if self.skipped:
            text += f", {len(self.skipped)} skipped (first: row {self.skipped[0][0]}: {self.skipped[0][2]})"
        for note in self.notes:
            text += f"; {note}"
        return text


@dataclass
class Recording:
    """A parsed recording: its folder, its name (the folder's name) and its log with resolved image paths."""

    root: Path
    log: pd.DataFrame
    #: Warnings about the log (counted, e.g. empty driving values read as 0); `load_frames` reports them.
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.root.name

    def __len__(self) -> int:
        return len(self.log)

    def paths(self, camera: str = "center") -> list[Path | None]:
        """Resolved image paths of one camera (None where the log names no file or it is missing)."""
        return list(self.log[f"{camera}_path"])


def _looks_like_header(first_row: Sequence[str]) -> bool:
    """A header names the 'center' column somewhere (a data row has an image path there, never that word)."""
    return any(c.strip().lower() == "center" for c in first_row)


def _column_name(cell: str) -> str:
    name = cell.strip()
    return name.lower() if name.lower() in UDACITY_COLUMNS else name


def resolve_image(root: Path, raw: str) -> Path | None:
    """Find the image a log cell names: as given (absolute or relative to the recording), else by file name in IMG/."""
    raw = (raw or "").strip()
    if not raw or raw.lower() == "nan":
        return None
    direct = Path(raw)
    candidates = [direct] if direct.is_absolute() else [root / direct]
    name = raw.replace("\\", "/").rsplit("/", 1)[-1]
    candidates.append(root / IMAGE_DIR / name)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    return None


def read_log(root: str | os.PathLike) -> pd.DataFrame:
    """Parse `driving_log.csv` of a recording folder into a DataFrame with the Udacity columns first.

    Adds `center_path`, `left_path`, `right_path` (resolved, or None) and `row` (0-based data row of the CSV).
    A header may come in any column order; a UTF-8 BOM is ignored. Empty driving values are read as 0 and
    counted in `log.attrs["notes"]`. Raises DataError for a missing folder or log, an empty log, a row that
    lacks Udacity fields, or non-numeric driving values.
    """
    root = Path(root)
    log_path = root / LOG_NAME
    if not root.is_dir():
        raise DataError(f"recording folder not found: {root}")
    if not log_path.is_file():
        raise DataError(f"no {LOG_NAME} in recording folder {root}")
    text = log_path.read_text(encoding="utf-8-sig", errors="replace")
    rows = [r for r in csv.reader(io.StringIO(text), skipinitialspace=True) if any(c.strip() for c in r)]
    if not rows:
        raise DataError(f"{log_path} is empty")
    if _looks_like_header(rows[0]):
        header = [_column_name(c) for c in rows[0]]
        repeated = sorted({c for c in header if header.count(c) > 1})
        if repeated:
            raise DataError(f"{log_path}: the header repeats column(s) {', '.join(repeated)}")
        rows = rows[1:]
    else:
        width = max(len(r) for r in rows)
        if width < len(UDACITY_COLUMNS):
            raise DataError(f"{log_path}: expected at least {len(UDACITY_COLUMNS)} columns, found {width}")
        header = list(UDACITY_COLUMNS) + [f"extra_{i}" for i in range(width - len(UDACITY_COLUMNS))]
    if not rows:
        raise DataError(f"{log_path} has a header but no frames")
    needed = max((header.index(c) for c in UDACITY_COLUMNS if c in header), default=0) + 1
    for i, r in enumerate(rows):
        if len(r) < needed:
            raise DataError(f"{log_path}, row {i + 1}: {len(r)} fields, the driving columns need {needed}")
        if len(r) < len(header):
            r.extend([""] * (len(header) - len(r)))
        elif len(r) > len(header):
            raise DataError(f"{log_path}, row {i + 1}: {len(r)} fields, the header has {len(header)}")
    log = pd.DataFrame(rows, columns=header)
    for col in log.columns:
        log[col] = log[col].str.strip()
    notes = []
    for col in NUMERIC_COLUMNS:
        if col in log:
            empty = int((log[col] == "").sum())
            if empty:
                notes.append(f"{empty} empty {col!r} cell(s) read as 0 (first: row "
                             f"{int(np.flatnonzero((log[col] == '').to_numpy())[0]) + 1})")
            values = pd.to_numeric(log[col].replace("", "0"), errors="coerce")
            bad = values.isna() | ~np.isfinite(values.to_numpy(dtype=float, na_value=np.nan))
            if bad.any():
                i = int(np.flatnonzero(bad.to_numpy())[0])
                raise DataError(f"{log_path}, row {i + 1}: column {col!r} is not a finite number: {log[col].iloc[i]!r}")
            log[col] = values.astype(float)
    for col in log.columns:
        if col in NUMERIC_COLUMNS or col in UDACITY_COLUMNS[:3]:
            continue
        converted = pd.to_numeric(log[col], errors="coerce")
        if converted.notna().sum() == (log[col] != "").sum() and (log[col] != "").any():
            log[col] = converted
    if "center" not in log:
        raise DataError(f"{log_path}: no 'center' column")
    for cam in ("center", "left", "right"):
        cells = log[cam] if cam in log else pd.Series([""] * len(log))
        log[f"{cam}_path"] = [resolve_image(root, c) for c in cells]
    log["row"] = np.arange(len(log))
    log.attrs["notes"] = notes
    return log


def read_recording(root: str | os.PathLike) -> Recording:
    """Open a recording folder (see `read_log`)."""
    root = Path(root)
    log = read_log(root)
    return Recording(root=root, log=log, notes=list(log.attrs.get("notes", [])))


def decode_image(path: Path) -> np.ndarray:
    """Decode one image file to an RGB uint8 array of shape (H, W, 3) (the camera's decoder, `decode_jpeg`)."""
    return decode_jpeg(str(path))


def load_frames(
    recording: Recording,
    *,
    camera: str = "center",
    transform: Callable[[np.ndarray], np.ndarray] | None = None,
    skip_bad: bool = False,
    workers: int | None = None,
    rows: Iterable[int] | None = None,
) -> tuple[np.ndarray, np.ndarray, LoadReport]:
    """Decode the frames of one camera in parallel, applying `transform` to each as soon as it is decoded.

    Returns (frames, kept_rows, report): `frames` stacks the transformed images, `kept_rows` are the log rows
    they belong to. A missing or corrupt image raises DataError naming the file and row, unless `skip_bad`,
    in which case it is counted in `report.skipped`. So is an image that `transform` refuses (too small to crop)
    or whose size differs from the first frame's. Applying `transform` per image (e.g. crop and resize)
    keeps peak memory at the size of the result, not of the raw frames.
    """
    paths = recording.paths(camera)
    cells = list(recording.log[camera]) if camera in recording.log else [""] * len(paths)
    selected = list(range(len(paths))) if rows is None else list(rows)
    report = LoadReport(notes=list(recording.notes))

    def work(i: int) -> tuple[int, np.ndarray | None, str, tuple[int, ...]]:
        path = paths[i]
        if path is None:
            return i, None, f"image not found: {cells[i] or '(empty cell)'}", ()
        try:
            image = decode_image(path)
        except Exception as exc:  # PIL raises many types for corrupt files
            return i, None, f"cannot decode {path}: {exc}", ()
        try:
            return i, (transform(image) if transform else image), "", image.shape
        except DataError as exc:
            return i, None, f"{path} ({image.shape[1]}x{image.shape[0]}): {exc}", image.shape

    n_workers = workers or min(8, (os.cpu_count() or 2) * 2)
    kept: list[int] = []
    out: list[np.ndarray] = []
    size: tuple[int, ...] = ()
    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        for i, image, why, shape in pool.map(work, selected):
            if image is not None and size and shape != size:
                image, why = None, (f"{paths[i]} is {shape[1]}x{shape[0]}, the recording's first frame "
                                    f"{size[1]}x{size[0]}")
            if image is None:
                if not skip_bad:
                    raise DataError(f"{recording.root / LOG_NAME}, row {i + 1}, {camera} image: {why}")
                report.skipped.append((i + 1, str(paths[i] or cells[i]), why))
                continue
            size = size or shape
            kept.append(i)
            out.append(image)
    if size and tuple(size[:2]) != CAMERA_SIZE:
        report.notes.append(f"{camera} frames are {size[1]}x{size[0]}, not the simulator's "
                            f"{CAMERA_SIZE[1]}x{CAMERA_SIZE[0]}: resized by the preprocessing")
    report.loaded = len(out)
    if not out:
        raise DataError(f"no loadable {camera} frames in {recording.root}")
    return np.stack(out), np.asarray(kept, dtype=np.int64), report


def load_frames_shared(
    recording: Recording,
    needs: Mapping[str, tuple[Callable[[np.ndarray], np.ndarray], np.ndarray | None]],
    *,
    camera: str = "center",
    workers: int | None = None,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Decode each needed image of one camera once and prepare it for every consumer that needs its row.

    `needs` maps a name to (transform, rows): `rows` a boolean mask over the log's rows, None for all. Returns
    name -> (frames, rows), the prepared frames of that consumer's rows in order. Several monitors with different
    preprocessing (or a strided one that scores every N-th frame) thus share one JPEG decode per frame. A missing
    or corrupt image raises DataError naming the file and row.
    """
    n = len(recording)
    masks = {name: (np.ones(n, dtype=bool) if rows is None else np.asarray(rows, dtype=bool))
             for name, (_, rows) in needs.items()}
    for name, mask in masks.items():
        if mask.shape != (n,):
            raise ValueError(f"rows of {name!r}: a mask of {n} rows expected, got shape {mask.shape}")
    union = np.flatnonzero(np.logical_or.reduce(list(masks.values()))) if masks else np.zeros(0, dtype=np.int64)
    paths = recording.paths(camera)

    def work(i: int) -> dict[str, np.ndarray]:
        path = paths[i]
        if path is None:
            raise DataError(f"{recording.root / LOG_NAME}, row {i + 1}, {camera} image: image not found")
        try:
            image = decode_image(path)
        except Exception as exc:  # PIL raises many types for corrupt files
            raise DataError(f"{recording.root / LOG_NAME}, row {i + 1}, {camera} image: cannot decode {path}: "
                            f"{exc}") from None
        return {name: transform(image) for name, (transform, _) in needs.items() if masks[name][i]}

    out: dict[str, list[np.ndarray]] = {name: [] for name in needs}
    with ThreadPoolExecutor(max_workers=workers or min(8, (os.cpu_count() or 2) * 2)) as pool:
        for prepared in pool.map(work, union):
            for name, frame in prepared.items():
                out[name].append(frame)
    return {name: (np.stack(frames) if frames else np.zeros((0,), dtype=np.uint8), np.flatnonzero(masks[name]))
            for name, frames in out.items()}


class RecordingWriter:
    """Write a recording frame by frame in the Udacity format, flushing each row as it is written.

    Parameters
    ----------
    root : folder to create (``IMG/`` inside it).
    extra_columns : columns after the seven Udacity ones, e.g. `SIM_COLUMNS` (+ `MONITOR_COLUMNS`).
    """

    def __init__(self, root: str | os.PathLike, extra_columns: Sequence[str] = SIM_COLUMNS) -> None:
        self.root = Path(root)
        self.columns = list(UDACITY_COLUMNS) + [c for c in extra_columns if c not in UDACITY_COLUMNS]
        (self.root / IMAGE_DIR).mkdir(parents=True, exist_ok=True)
        self._fh = open(self.root / LOG_NAME, "w", newline="", encoding="utf-8")  # noqa: SIM115 (closed in close())
        self._csv = csv.DictWriter(self._fh, fieldnames=self.columns, extrasaction="raise")
        self._csv.writeheader()
        self._fh.flush()
        self.count = 0

    def write(
        self,
        center: np.ndarray,
        left: np.ndarray | None = None,
        right: np.ndarray | None = None,
        *,
        name: str | None = None,
        **fields: object,
    ) -> None:
        """Save the camera images as JPEG (atomically) and append one CSV row with `fields`."""
        stem = name or f"{self.count:06d}"
        row: dict[str, object] = {c: "" for c in self.columns}
        for cam, image in (("center", center), ("left", left), ("right", right)):
            if image is None:
                continue
            rel = f"{IMAGE_DIR}/{cam}_{stem}.jpg"
            atomic_write_bytes(self.root / rel, jpeg_bytes(image), durable=False)  # a camera frame's own bytes
            row[cam] = rel
        for key, value in fields.items():
            if key not in row:
                raise KeyError(f"unknown recording column {key!r}; known: {', '.join(self.columns)}")
            row[key] = f"{value:{FLOAT_FORMAT}}" if isinstance(value, float) else value
        self._csv.writerow(row)
        self._fh.flush()
        self.count += 1

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def frame_rate(log: pd.DataFrame) -> float:
    """Frames per second of a recording, from its time_s column (12 when it has none)."""
    if "time_s" not in log or len(log) < 2:
        return 12.0
    dt = np.diff(pd.to_numeric(log["time_s"], errors="coerce").to_numpy())
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return float(1.0 / np.median(dt)) if len(dt) else 12.0


def concatenate_recordings(parts: Sequence[str | os.PathLike], out: str | os.PathLike) -> int:
    """Join recordings written by `RecordingWriter` into a new folder `out`, exactly as one writer would have
    written them in order: rows appended, images renumbered (the writer's default names). Returns the row count.

    Lets parallel jobs write the parts of one recording (the study's collection: one job per direction). The
    images are hard-linked (copied across file systems), so the parts stay whole until the caller removes them.
    """
    out = Path(out)
    if out.exists():
        raise DataError(f"{out} exists: recordings are joined into a new folder")
    (out / IMAGE_DIR).mkdir(parents=True)
    header: list[str] | None = None
    count = 0
    with open(out / LOG_NAME, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        for part in map(Path, parts):
            with open(part / LOG_NAME, newline="", encoding="utf-8") as src:
                rows = csv.reader(src)
                columns = next(rows, None)
                if header is None and columns is not None:
                    header = columns
                    writer.writerow(header)
                elif columns != header:
                    raise DataError(f"{part}: columns {columns} differ from the first part's {header}")
                cameras = [i for i, c in enumerate(header or ()) if c in ("center", "left", "right")]
                for row in rows:
                    for i in cameras:
                        if row[i]:
                            rel = f"{IMAGE_DIR}/{header[i]}_{count:06d}.jpg"  # type: ignore[index]
                            _link_or_copy(part / row[i], out / rel)
                            row[i] = rel
                    writer.writerow(row)
                    count += 1
        fh.flush()
        os.fsync(fh.fileno())
    return count


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)
