"""``labkit grade``: grade a class's exported results, every number recomputed from its data.

Grade every submission folder in SUBMISSIONS_DIR (one folder per student with its results.json
and the data files it names). Each number is recomputed from the student's own data within
documented tolerances (docs/results-schema.md); the mystery effect is checked against the answer
keys written by `labkit mystery`. Writes one row per student, one column per item ('pass: ...' /
'fail: ...'), prints a class summary and saves it as PNG.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from labkit.cli import args as checks
from labkit.cli.args import add_force


def register(sub: argparse._SubParsersAction) -> None:
    # the description is this module's docstring after its first line
    p = sub.add_parser("grade", help="grade a folder of student submissions (results.json + data files) into grades.csv",
                       description=__doc__.split("\n\n", 1)[1].strip(),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("submissions", metavar="SUBMISSIONS_DIR", help="folder with one folder per student")
    p.add_argument("--out", default="grades.csv",
                   help="grades table to write (default grades.csv); never inside SUBMISSIONS_DIR; an existing "
                        "file is refused unless --force")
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
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="seconds one submission may take before its row says so (default 30)")
    p.add_argument("--quiet", action="store_true", help="no progress counter on stderr (in a notebook: no bar)")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="grade a submissions folder (or use answer keys) marked '# status: incomplete' by an "
                        "interrupted `labkit class collect` / `handout` (default: refuse)")
    add_force(p, "grades table and chart")
    p.set_defaults(func=run, on_interrupt="grades.csv was not written (an existing one is unchanged)")


def _progress(stream):
    """A one-line counter ``graded 12/300 (s012)``, redrawn in place on a terminal."""
    tty = stream.isatty()

    def show(done: int, total: int, label: str) -> None:
        if tty:
            stream.write(f"\rgraded {done}/{total} ({label[:30]})\033[K")
            if done == total:
                stream.write("\n")
        elif done == total or done % max(1, total // 10) == 0:
            stream.write(f"graded {done}/{total}\n")
        stream.flush()

    return show


def run(args: argparse.Namespace) -> int:
    from labkit import safefiles
    from labkit.errors import ParameterError
    from labkit.instructor.grading import DEFAULT_TIME_LIMIT, grade
    from labkit.progress import command_progress

    jobs = checks.count("--jobs", args.jobs, 1, 64)
    limit = DEFAULT_TIME_LIMIT if args.time_limit is None else \
        checks.number("--time-limit", args.time_limit, "s", 0.0, 3600.0, lo_open=True)
    subs = Path(args.submissions)
    if not subs.is_dir():
        raise ParameterError(f"submissions folder {str(subs)!r} does not exist or is not a folder.")
    out = Path(args.out)
    png = Path(args.summary) if args.summary else out.with_name(out.stem + "-summary.png")
    for path, what in ((out, "--out"), (png, "--summary")):
        if safefiles.inside(path, subs):
            raise ParameterError(f"{what} {str(path)!r} is inside the submissions folder {str(subs)!r}; write "
                                 "the grades elsewhere (a student's file must never be replaced).")
        if args.key and safefiles.inside(path, args.key):
            raise ParameterError(f"{what} {str(path)!r} is inside the answer-key folder; write the grades elsewhere.")
    if out.resolve() == png.resolve():
        raise ParameterError(f"--summary {str(png)!r} is the same file as --out; choose another name.")
    created = [str(p.parent) for p in (out, png) if not p.parent.exists()]
    named_png = args.summary is not None     # a name the user gave, not one derived from --out
    for p, what, named in ((out, "grades table", True), (png, "summary chart", named_png)):
        if p.parent.exists():
            safefiles.check_output(p, force=args.force, what=what, named=named)
    lessons = None
    if args.lessons is not None:
        lessons = [x.strip() for x in args.lessons.split(",") if x.strip()]
        if not lessons:
            raise ParameterError(f"--lessons {args.lessons!r} names no lesson; give lesson names separated by "
                                 "commas (e.g. 02-inertia,03-step-test), or leave --lessons out to grade all.")
    _check_complete(subs, args.key, args.allow_incomplete)
    progress = None if args.quiet else command_progress("grading", lambda: _progress(sys.stderr))
    grades = grade(subs, args.key, lessons, jobs=jobs, progress=progress, time_limit=limit)
    for folder in dict.fromkeys(created):
        os.makedirs(folder, exist_ok=True)
        print(f"created the folder {folder!r}", file=sys.stderr)
    fig = grades.plot_summary()
    # both are written to temporary files first and renamed at the end: both or neither
    with safefiles.atomic_path(png, force=args.force, what="summary chart", named=named_png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
        grades.to_csv(out, force=args.force)
    print(grades.summary())
    print(f"grades saved to {str(out)!r}, summary chart to {str(png)!r}")
    return 0


def _check_complete(subs: Path, keys, allow: bool) -> None:
    """Refuse a submissions folder, or an answer-key folder, that an interrupted `labkit class collect` /
    `handout` marked incomplete (unless ``allow``)."""
    from labkit import safefiles
    from labkit.errors import LabkitError, ParameterError

    if safefiles.folder_status(subs) == "incomplete" and not allow:
        raise ParameterError(f"submissions folder {str(subs)!r} is marked '# status: incomplete': the `labkit class "
                             "collect` that wrote it did not finish, so students may be missing. Collect again into "
                             "a new folder, or pass --allow-incomplete to grade it as it is.")
    roster = Path(keys) / "handout.json" if keys else None
    if roster is not None and os.path.isfile(roster) and not os.path.islink(roster):
        try:   # (a damaged record is the handout's business; here only its mark counts)
            status = safefiles.load_json(roster, max_bytes=safefiles.STATE_MAX_BYTES, what="handout record",
                                         schema={"status?": str}).get("status")
        except LabkitError:
            status = None
        if status == "incomplete" and not allow:
            raise ParameterError(f"the answer keys in {str(keys)!r} are from a `labkit class handout` that did not "
                                 "finish (handout.json says 'incomplete'): run the handout again to finish it, or "
                                 "pass --allow-incomplete to grade with the keys there are.")
