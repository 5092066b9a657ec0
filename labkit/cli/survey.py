"""``labkit survey``: the course survey's statistics (paper Table 3) and chart (Fig. 8).

Read a survey CSV (header = question texts, one row per respondent, answers 1-5 or blank) and
print per question n, median, mean, mode (ties: the lowest), min and max, as the paper's Table
3; save the response distribution as a diverging stacked bar chart (the paper's Fig. 8). Blank
answers are missing; invalid ones are reported with their row and left out.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from labkit.cli.args import add_force


def register(sub: argparse._SubParsersAction) -> None:
    # the description is this module's docstring after its first line
    p = sub.add_parser("survey", help="survey statistics per question (median, mean, mode, min, max, n) and a diverging bar chart",
                       description=__doc__.split("\n\n", 1)[1].strip(),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE.csv", help="survey answers (CSV)")
    p.add_argument("--out", default=".", metavar="DIR",
                   help="folder for the chart FILE-distribution.png (default: current folder)")
    p.add_argument("--json", action="store_true",
                   help='print one JSON object {"questions": [{"question", "n", "median", "mean", '
                        '"mode", "min", "max"}, ...]} on stdout instead of the table')
    add_force(p, "chart")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from labkit.instructor import survey

    created = not Path(args.out).exists()
    report = survey.analyse(args.file, out_dir=args.out, force=args.force)
    if created:
        print(f"labkit survey: created the folder {args.out!r}", file=sys.stderr)
    for problem in report.data.problems:
        print(f"labkit survey: {problem}", file=sys.stderr)
    if args.json:
        print(survey.dumps(report.stats))
        print(f"labkit survey: chart saved to {str(report.figure_path)!r}", file=sys.stderr)
    else:
        n_resp = report.data.answers.shape[0]
        print(f"{report.data.source}: {n_resp} respondents, {len(report.stats)} questions, "
              f"{len(report.data.problems)} answer(s) left out")
        print(survey.format_table(report.stats))
        print(f"chart saved to {str(report.figure_path)!r}")
    return 0
