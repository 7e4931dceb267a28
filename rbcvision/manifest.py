"""The manifest: one row per recording, shared by ``batch`` and ``figures``.

A CSV with the columns ``path, um_per_px, fps`` and optionally ``solution,
dp_mbar, position_mm, viscosity_mPas``. Relative paths are relative to the
manifest's folder. Each recording's results live in ``<out>/<key>/`` where
``key`` is its path relative to the manifest without the extension, so two
folders can each hold a ``rec.avi``; a path that is a symbolic link keeps the
name it is listed under.

The paper's media are ``BS``, ``BS+Dex70`` and ``BS+Dex150``, spelt in any case,
with or without spaces and the ``BS+`` prefix (``Dex70``, ``bs + dex 150``,
``dextran70``; ``buffer`` for BS). Any other medium is accepted where its row
gives ``viscosity_mPas``.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path, PurePosixPath

import pandas as pd

from .errors import RbcVisionError

REQUIRED = ("path", "um_per_px", "fps")
OPTIONAL = {"solution": "", "dp_mbar": math.nan, "position_mm": math.nan,
            "viscosity_mPas": math.nan}
SOLUTIONS = ("BS", "BS+Dex70", "BS+Dex150")
_ALIASES = {"bs": "BS", "buffer": "BS", "dex70": "BS+Dex70", "dex150": "BS+Dex150"}
ACCEPTED = ("BS (buffer)", "BS+Dex70 (Dex70)", "BS+Dex150 (Dex150)")


def canonical_solution(text: str) -> str | None:
    """The paper's name of a medium spelt another way, or None if it is not one of them.

    >>> canonical_solution("dex 70"), canonical_solution("BS + Dex150"), canonical_solution("PBS")
    ('BS+Dex70', 'BS+Dex150', None)
    """
    key = re.sub(r"[\s_\-]", "", str(text).lower()).replace("dextran", "dex")
    if key.startswith("bs+"):
        key = key[3:]
    return _ALIASES.get(key)


def read_manifest(path) -> pd.DataFrame:
    """Read and check a manifest.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    DataFrame
        Columns ``path`` (absolute, str), ``um_per_px``, ``fps`` (float; NaN when a
        cell is empty: calibration then comes from the recording's sidecar or
        metadata), ``solution`` (str, "" if absent), ``dp_mbar``, ``position_mm``,
        ``viscosity_mPas`` (float, NaN if absent) and ``key`` (str, the output
        sub-folder), in manifest order.

    Raises
    ------
    RbcVisionError
        Missing or unreadable file, missing columns, bad numbers, duplicate keys.
    """
    path = Path(path)
    if not path.is_file():
        raise RbcVisionError(f"no such manifest: {path}")
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise RbcVisionError(f"{path}: the manifest is empty; expected a CSV header "
                             f"{','.join(REQUIRED)}") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise RbcVisionError(f"{path}: not a readable CSV ({exc})") from None
    raw.columns = [c.strip() for c in raw.columns]
    missing = [c for c in REQUIRED if c not in raw.columns]
    if missing:
        raise RbcVisionError(f"{path}: manifest lacks column(s) {missing}; "
                             f"expected at least {list(REQUIRED)}")
    if raw.empty:
        raise RbcVisionError(f"{path}: the manifest has no recordings")
    base = Path(os.path.abspath(path)).parent
    out = pd.DataFrame({"path": [str(_resolve(base, p, path, i)) for i, p in
                                 enumerate(raw["path"].str.strip())]})
    for col in ("um_per_px", "fps"):
        out[col] = _numbers(raw[col], col, path, positive=True)
    for col, default in OPTIONAL.items():
        if col not in raw.columns:
            out[col] = default
        elif col == "solution":
            out[col] = raw[col].str.strip()
        else:
            out[col] = _numbers(raw[col], col, path, positive=col == "viscosity_mPas")
    out["solution"] = _solutions(out, path)
    out["key"] = [_key(base, Path(p)) for p in out["path"]]
    dup = out["key"][out["key"].duplicated()].tolist()
    if dup:
        raise RbcVisionError(f"{path}: recordings listed twice (or differing only in "
                             f"extension): {dup}")
    return out


def _solutions(out: pd.DataFrame, manifest: Path) -> pd.Series:
    """The paper's media under their canonical names; others need their viscosity."""
    canon = out["solution"].map(lambda s: canonical_solution(s) if s else "")
    other = canon.isna()
    bad = sorted(set(out.loc[other & out["viscosity_mPas"].isna(), "solution"]))
    if bad:
        raise RbcVisionError(
            f"{manifest}: unknown solution(s) {bad} and no viscosity_mPas; accepted: "
            f"{', '.join(ACCEPTED)}; for another medium add a viscosity_mPas column")
    return canon.where(~other, out["solution"])


def _resolve(base: Path, text: str, manifest: Path, row: int) -> Path:
    if not text:
        raise RbcVisionError(f"{manifest}: row {row + 2} has an empty path")
    p = Path(text).expanduser()
    # abspath, not resolve: a symbolic link keeps its own name (and so its key)
    return Path(os.path.abspath(p if p.is_absolute() else base / p))


def _key(base: Path, p: Path) -> str:
    try:
        rel = p.relative_to(base)
    except ValueError:  # outside the manifest's folder: keep the absolute layout
        rel = Path(*p.parts[1:])
    rel = PurePosixPath(rel.as_posix())
    return str(rel.with_suffix("")) if rel.suffix else str(rel)


def _numbers(col: pd.Series, name: str, manifest: Path, *, positive: bool) -> pd.Series:
    text = col.str.strip()
    values = pd.to_numeric(text.where(text != ""), errors="coerce")
    bad = text[(text != "") & values.isna()]
    if len(bad):
        raise RbcVisionError(f"{manifest}: column {name} has non-numeric value "
                             f"{bad.iloc[0]!r} (row {bad.index[0] + 2})")
    if positive and (values <= 0).any():
        row = int(values.index[(values <= 0).to_numpy()][0]) + 2
        raise RbcVisionError(f"{manifest}: column {name} must be positive (row {row})")
    return values.astype(float)
