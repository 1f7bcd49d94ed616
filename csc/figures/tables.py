"""The density → speed lookup table, as the paper prints it: one row per density bin, one
column per road type (or group), in CSV, Markdown and a LaTeX `tabular`."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd


def lookup_table(profiles: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Wide table: `density_bin`, then `<road>_kph` and `<road>_n` for each profile."""
    out: pd.DataFrame | None = None
    for name, table in profiles.items():
        part = table[["density_bin", "mean_kph", "n_samples"]].rename(
            columns={"mean_kph": f"{name}_kph", "n_samples": f"{name}_n"}
        )
        out = part if out is None else out.merge(part, on="density_bin", how="outer", sort=False)
    if out is None:
        return pd.DataFrame({"density_bin": pd.Series(dtype=str)})
    return out.reset_index(drop=True)


def _cell(value: object, digits: int = 1) -> str:
    if isinstance(value, float | np.floating):
        return "–" if not np.isfinite(value) else f"{value:.{digits}f}"
    if isinstance(value, int | np.integer):
        return f"{int(value):,}"
    return str(value)


def _header(column: str) -> str:
    if column == "density_bin":
        return "density"
    road, _, kind = column.rpartition("_")
    return f"{road} (km/h)" if kind == "kph" else f"{road} n"


def to_markdown(table: pd.DataFrame) -> str:
    """The lookup table as a Markdown table (speeds to 0.1 km/h, missing ones as –)."""
    cols = list(table.columns)
    lines = [
        "| " + " | ".join(_header(c) for c in cols) + " |",
        "|" + "|".join("---" if c == "density_bin" else "---:" for c in cols) + "|",
    ]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in table.itertuples(False)]
    return "\n".join(lines) + "\n"


def _latex_escape(text: str) -> str:
    for a, b in (
        ("\\", r"\textbackslash{}"),
        ("&", r"\&"),
        ("%", r"\%"),
        ("_", r"\_"),
        ("#", r"\#"),
    ):
        text = text.replace(a, b)
    return text.replace("–", "--")


def to_latex(table: pd.DataFrame, caption: str = "") -> str:
    """The lookup table as a LaTeX `tabular`, CAPTION as its first (comment) line."""
    cols = list(table.columns)
    spec = "l" + "r" * (len(cols) - 1)
    body = [
        " & ".join(_latex_escape(_cell(v)) for v in row) + r" \\" for row in table.itertuples(False)
    ]
    lines = [
        f"% {caption}" if caption else "% csc lookup table",
        rf"\begin{{tabular}}{{{spec}}}",
        r"\hline",
        " & ".join(_latex_escape(_header(c)) for c in cols) + r" \\",
        r"\hline",
        *body,
        r"\hline",
        r"\end{tabular}",
    ]
    return "\n".join(lines) + "\n"
