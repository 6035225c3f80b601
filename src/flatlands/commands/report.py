"""``flatlands report``: the paper's tables and figures from evaluate outputs."""

from __future__ import annotations

import argparse

from flatlands.commands._common import COUNT, POSITIVE_INT, report_module
from flatlands.report.config import HTML_FILE, MARKDOWN_FILE, ReportConfig


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "report", help="one Markdown + HTML report with every table and figure",
        description="Turn `flatlands evaluate` outputs (one per method), sweep folders "
        "(`evaluate --guidance a b c`) and multi-solution studies (`flatlands multisolution`), "
        "or folders holding them (a `flatlands benchmark` output), into REPORT/report.md, a "
        "self-contained REPORT/report.html and REPORT/figures/*.png. Tables are recomputed "
        "from the per-observation CSVs; the figures' maps come from the data each run.json "
        "names (or --data).",
    )
    parser.add_argument("results", nargs="+", metavar="RESULTS",
                        help="evaluate outputs, sweeps, studies, or folders holding them")
    parser.add_argument("--out", required=True,
                        help="report folder REPORT (an earlier report there is replaced; a "
                        "folder holding other files is refused)")
    parser.add_argument("--data", default=None,
                        help="data set of the figures' maps, when the one in run.json moved")
    parser.add_argument("--title", default=ReportConfig.title, help="page title")
    parser.add_argument("--gallery", type=COUNT, default=ReportConfig.gallery, metavar="N",
                        help=f"observations in the qualitative grid (default: "
                        f"{ReportConfig.gallery})")
    parser.add_argument("--dpi", type=POSITIVE_INT, default=ReportConfig.dpi,
                        help=f"figure resolution (default: {ReportConfig.dpi})")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    build_report = report_module("flatlands.report.build").build_report

    config = ReportConfig(title=args.title, gallery=args.gallery, data=args.data, dpi=args.dpi)
    manifest = build_report(args.results, args.out, config)
    print(f"report of {len(manifest['methods'])} methods, {len(manifest['figures'])} figures: "
          f"{args.out}/{MARKDOWN_FILE}, {args.out}/{HTML_FILE}")
    for note in manifest["notes"]:
        print(f"note: {note}")
    return 0
