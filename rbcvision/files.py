"""Generic file writing: atomic files and folders, JSON, tables, package versions.

The bottom layer every other module may write through (the simulator, the
renderer, statistics, figures and the pipeline alike); it knows nothing of
cells or stages. Every file goes to a temporary name in the same folder and is
renamed into place (``os.replace`` is atomic on POSIX), so nothing half-written
is ever left behind. :class:`AtomicDir` stages a whole result folder and moves
it into place only when every file is written.
"""

from __future__ import annotations

import contextlib
import fnmatch
import functools
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import RbcVisionError

#: Table formats, by file suffix.
FORMATS = ("parquet", "csv")


@functools.lru_cache(maxsize=1)
def _umask() -> int:
    """The process's umask, read without setting it (``os.umask`` changes it, which
    another thread could observe)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    old = os.umask(0o022)   # no /proc: the portable way, restored at once
    os.umask(old)
    return old


def _as_created(path: Path, *, folder: bool = False) -> None:
    """Give a temporary file or folder the permissions ``open``/``mkdir`` would have:
    ``mkstemp``/``mkdtemp`` make them private (0600/0700) whatever the umask."""
    os.chmod(path, (0o777 if folder else 0o666) & ~_umask())


def _cannot_write(where: Path, exc: OSError) -> RbcVisionError:
    """One line naming the user's folder (not our temporary name) and the reason."""
    reason = exc.strerror or exc.__class__.__name__
    return RbcVisionError(f"cannot write into {where}: {reason}")


def _make_parent(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _cannot_write(path.parent, exc) from None


def _tmp_path(path: Path) -> Path:
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _cannot_write(path.parent, exc) from None
    os.close(fd)
    _as_created(Path(tmp))
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path that becomes ``path`` when the block succeeds.

    The file gets the permissions of a newly created file under the umask.
    """
    path = Path(path)
    _make_parent(path)
    tmp = _tmp_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _json_default(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return None if not np.isfinite(obj) else float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def _finite(obj):
    """Replace NaN and infinities by None so the JSON is standard."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def dumps_json(obj) -> str:
    """Serialise ``obj`` as standard JSON (NaN becomes null)."""
    return json.dumps(_finite(obj), indent=2, default=_json_default, allow_nan=False)


def write_json(obj, path) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(dumps_json(obj) + "\n")
    return path


#: Packages whose versions are written next to every output.
VERSIONED = ("numpy", "scipy", "pandas", "opencv-python-headless", "scikit-image", "trackpy",
             "numba", "tifffile", "av", "pyarrow")


def versions(*extra: str) -> dict:
    """Versions of rbcvision, Python and its packages (plus ``extra`` distributions)."""
    import platform
    from importlib import metadata

    from . import __version__

    out = {"rbcvision": __version__, "python": platform.python_version(),
           "platform": platform.platform()}
    for name in (*VERSIONED, *extra):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def table_path(folder, name: str, fmt: str = "parquet") -> Path:
    """Path of table ``name`` in ``folder`` for format ``fmt``."""
    _check_format(fmt)
    return Path(folder) / f"{name}.{fmt}"


def write_table(df: pd.DataFrame, path, fmt: str | None = None) -> Path:
    """Write ``df`` to ``path`` (Parquet or CSV, from ``fmt`` or the suffix) atomically."""
    path = Path(path)
    fmt = fmt or path.suffix.lstrip(".")
    _check_format(fmt)
    with atomic_path(path) as tmp:
        if fmt == "parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False)
    return path


def read_table(path, name: str | None = None) -> pd.DataFrame:
    """Read a CSV or Parquet table; with ``name``, conform it to that schema.

    Raises
    ------
    RbcVisionError
        If the file is missing, empty, not a table, or lacks schema columns.
    """
    path = Path(path)
    if not path.is_file():
        raise RbcVisionError(f"no such table file: {path}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".parquet":
            df = pd.read_parquet(path)
        elif suffix in (".csv", ".txt"):
            df = pd.read_csv(path)
        else:
            raise RbcVisionError(f"{path}: expected a .csv or .parquet file, got {suffix!r}")
    except RbcVisionError:
        raise
    except Exception as exc:  # pandas/pyarrow raise many types for a corrupt file
        raise RbcVisionError(f"{path}: cannot read as a table ({exc.__class__.__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'empty'})") from None
    if name is not None:
        from . import contracts  # the schemas are looked up only for a named table

        df = contracts.conform(df, name, strict=True)
    return df


def find_table(folder, name: str) -> Path:
    """Path of table ``name`` in ``folder``, whichever format it was written in."""
    for fmt in FORMATS:
        p = table_path(folder, name, fmt)
        if p.is_file():
            return p
    raise RbcVisionError(f"no {name}.parquet or {name}.csv in {folder}")


def _check_format(fmt: str) -> None:
    if fmt not in FORMATS:
        raise RbcVisionError(f"unknown table format {fmt!r}; expected one of {FORMATS}")


def markdown_table(df: pd.DataFrame, *, digits: int = 3) -> str:
    """A GitHub-flavoured Markdown table (floats to ``digits`` significant digits)."""
    def fmt(v):
        if isinstance(v, float | np.floating):
            if not np.isfinite(v):
                return ""
            if v == round(v) and abs(v) < 1e6:
                return str(int(v))
            return f"{v:.{digits}g}"
        return str(v).replace("|", "\\|")

    head = "| " + " | ".join(map(str, df.columns)) + " |"
    rule = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(fmt(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, rule, *body]) + "\n"


def write_markdown(text: str, path) -> Path:
    """Write ``text`` (Markdown, or any text) to ``path`` atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


class AtomicDir:
    """Stage files for ``final`` in a hidden sibling folder; publish them together.

    Use as a context manager: ``with AtomicDir(out) as stage: write into stage``.
    On an exception the stage is removed and ``final`` is left as it was. On
    success the staged files replace ``final``'s:

    - ``final`` absent, or holding only entries that match ``owns`` (the files
      this kind of output writes, e.g. an earlier run's): the whole stage takes
      its place (two renames), so no file of the earlier run is left beside the
      new ones;
    - otherwise (a folder with the user's own files too): each staged file is
      moved in (one ``os.replace`` each, those listed in ``last`` last) and the
      earlier entries matching ``owns`` that this run did not write are removed.

    Parameters
    ----------
    final : str or Path
        The folder to publish.
    last : sequence of str
        Names moved in last (e.g. ``summary.json``: its presence marks a whole result).
    owns : sequence of str, optional
        Glob patterns of the entries this kind of output writes; default none (an
        earlier run's files are kept unless overwritten, the old behaviour).
    """

    def __init__(self, final, *, last=("summary.json",), owns=()):
        self.final = Path(final)
        self.last = tuple(last)
        self.owns = tuple(owns)
        self.stage: Path | None = None

    def __enter__(self) -> Path:
        _make_parent(self.final)
        if self.final.exists() and not self.final.is_dir():
            raise RbcVisionError(f"output {self.final} exists and is not a folder")
        try:
            self.stage = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.partial-",
                                               dir=self.final.parent))
        except OSError as exc:
            raise _cannot_write(self.final.parent, exc) from None
        _as_created(self.stage, folder=True)
        return self.stage

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                self._publish()
        finally:
            shutil.rmtree(self.stage, ignore_errors=True)
        return False

    def _owned(self, name: str) -> bool:
        return any(fnmatch.fnmatchcase(name, pattern) for pattern in self.owns)

    def _publish(self) -> None:
        if not self.final.exists():
            os.replace(self.stage, self.final)
            return
        earlier = list(self.final.iterdir())
        if self.owns and all(self._owned(p.name) for p in earlier):
            old = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.old-",
                                        dir=self.final.parent))
            os.replace(self.final, old / "out")
            os.replace(self.stage, self.final)
            shutil.rmtree(old, ignore_errors=True)
            return
        entries = sorted(self.stage.iterdir(), key=lambda p: p.name in self.last)
        for src in entries:
            dst = self.final / src.name
            if dst.is_dir() and not dst.is_symlink():
                shutil.rmtree(dst)
            os.replace(src, dst)
        written = {p.name for p in entries}
        for stale in earlier:
            if self._owned(stale.name) and stale.name not in written:
                if stale.is_dir() and not stale.is_symlink():
                    shutil.rmtree(stale)
                else:
                    stale.unlink()
