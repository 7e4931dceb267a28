"""The paper's tables as CSV and Markdown (tab:table0, table1, tableca, tablemedian,
table3) and the data behind every figure as CSV."""

from __future__ import annotations

from pathlib import Path

from ..files import markdown_table, write_markdown, write_table

__all__ = ["FIGURE_DATA", "TABLES", "markdown_table", "write_markdown", "write_tables"]

#: file label -> (statistics key, caption)
TABLES = {
    "table0": ("vmax", "Maximum flow velocity from Eq. 1 (converged) beside the paper's"),
    "table1": ("table1", "Average RBC velocity per pressure drop and solution"),
    "tableca": ("tableca", "Capillary number Ca = eta v a^2 / kappa"),
    "tablemedian": ("median", "Median cluster length (n = 2, 3, 4) with +(Q3 - median) "
                              "and -(median - Q1)"),
    "table3": ("table3", "Characteristic lengths of the hydrodynamic n = 2 clusters "
                         "(double bi-Gaussian fit)"),
}
#: figure label -> statistics keys whose data are written as <label>_data*.csv
FIGURE_DATA = {
    "dist": ("dist", "dist_summary"), "cluster_occ": ("cluster_occ",),
    "inter": ("inter_length", "inter_length_fit", "inter_gap", "inter_gap_fit"),
    "pdf_CT2": ("pdf_CT2",), "pure_hydro": ("pure_hydro",),
    "macro_shape_clas": ("macro_shape_clas", "hydro_share"),
    "pure_hydro_clas_shape": ("pure_hydro_clas_shape", "shape_class_share"),
}


def write_tables(stats: dict, out) -> list[Path]:
    """Write every table (CSV + Markdown) and figure data (CSV) into ``out``."""
    out = Path(out)
    paths = []
    for label, (key, caption) in TABLES.items():
        df = stats[key]
        paths.append(write_table(df, out / f"{label}.csv"))
        paths.append(write_markdown(f"# {label}: {caption}\n\n{markdown_table(df)}",
                                    out / f"{label}.md"))
    for label, keys in FIGURE_DATA.items():
        for i, key in enumerate(keys):
            suffix = "" if i == 0 else f"_{key}"
            paths.append(write_table(stats[key], out / f"{label}_data{suffix}.csv"))
    return paths
