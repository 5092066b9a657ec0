"""``labkit grade``: grade a class's exported results, every number recomputed from its data."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "grade",
        help="grade a folder of student submissions (results.json + data files) into grades.csv",
        description=(
            "Grade every submission folder in SUBMISSIONS_DIR (one folder per student with its "
            "results.json and the data files it names). Each number is recomputed from the student's "
            "own data within documented tolerances (docs/results-schema.md); the mystery effect is "
            "checked against the answer keys written by `labkit mystery`. Writes one row per student, "
            "one column per item ('pass: ...' / 'fail: ...'), prints a class summary and saves it as PNG."
        ),
    )
    p.add_argument("submissions", metavar="SUBMISSIONS_DIR", help="folder with one folder per student")
    p.add_argument("--out", default="grades.csv", help="grades table to write (default grades.csv)")
    p.add_argument("--key", metavar="KEYS_DIR", default=None,
                   help="folder with the mystery answer keys from `labkit mystery` (without it the "
                        "mystery-effect items are skipped)")
    p.add_argument("--lessons", default=None, metavar="L1,L2",
                   help="grade only these lessons, comma separated (e.g. 02-inertia,03-step-test; "
                        "default: all)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="grade in N worker processes (default 1)")
    p.add_argument("--summary", metavar="PNG", default=None,
                   help="class summary chart (default: next to --out, named <out>-summary.png)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from labkit.instructor.grading import grade

    lessons = [x.strip() for x in args.lessons.split(",") if x.strip()] if args.lessons else None
    grades = grade(args.submissions, args.key, lessons, jobs=args.jobs)
    out = grades.to_csv(args.out)
    png = Path(args.summary) if args.summary else out.with_name(out.stem + "-summary.png")
    png.parent.mkdir(parents=True, exist_ok=True)
    grades.plot_summary().savefig(png, dpi=110)
    print(grades.summary())
    print(f"grades saved to {str(out)!r}, summary chart to {str(png)!r}")
    return 0
