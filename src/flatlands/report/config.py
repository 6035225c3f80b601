"""What a report shows and where its files go (no matplotlib here: the CLI imports this
module even when the ``report`` extra is not installed)."""

from __future__ import annotations

from dataclasses import dataclass

MARKDOWN_FILE = "report.md"
HTML_FILE = "report.html"
JSON_FILE = "report.json"
FIGURES_DIR = "figures"


@dataclass(frozen=True)
class ReportConfig:
    """What the report shows.

    Attributes:
        title: the page title.
        gallery: observations in the qualitative grid (taken from every method's gallery).
        strip_rows: observations per sample strip (stochastic methods).
        data: the data set the maps of the figures come from; None = the one each
            evaluation's ``run.json`` names.
        dpi: figure resolution.
    """

    title: str = "FlatLands benchmark report"
    gallery: int = 4
    strip_rows: int = 3
    data: str | None = None
    dpi: int = 110
