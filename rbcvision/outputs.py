"""Writing results so that nothing half-written is ever left behind.

The functions live in :mod:`rbcvision.files`, the generic bottom layer; this
module re-exports them so that ``from rbcvision.outputs import write_table``
(and the rest) keeps working.
"""

from __future__ import annotations

from .files import (
    FORMATS,
    VERSIONED,
    AtomicDir,
    atomic_path,
    dumps_json,
    find_table,
    read_table,
    table_path,
    versions,
    write_json,
    write_table,
)

__all__ = ["FORMATS", "VERSIONED", "AtomicDir", "atomic_path", "dumps_json", "find_table",
           "read_table", "table_path", "versions", "write_json", "write_table"]
