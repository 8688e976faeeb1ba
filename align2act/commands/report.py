"""`align2act report DIR`: report.md and the static HTML report (DIR/report/index.html) of an evaluation.

DIR is an `align2act evaluate --out` folder, finished or not (an interrupted or running evaluation is
reported from the results stored so far). Per-scenario pages animate the jobs whose trace was kept
(`evaluate --render`); the others show their scores only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..atomic import write_atomic


def register(subparsers) -> None:
    p = subparsers.add_parser("report", help="report.md and an HTML report (tables, plots, animations) of an "
                                             "evaluation folder", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir", type=Path, metavar="DIR", help="the --out folder of `align2act evaluate`")
    p.add_argument("--html-dir", type=Path, default=None, metavar="FOLDER", help="where the HTML goes "
                                                                                 "(default: DIR/report)")
    p.add_argument("--animate", nargs="*", default=None, metavar="PLANNER",
                   help="animate only these planners' traces (default: every stored trace; none: `--animate`)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..reporting import tables
    from ..reporting.html import write_report

    report_run = tables.load_run(args.dir)
    md = write_atomic(args.dir / "report.md", tables.markdown(report_run))
    index = write_report(args.dir, report_run, animate_specs=args.animate, folder=args.html_dir)
    print(f"wrote {md}, {index}")
    return 0
