"""``labkit lessons update``: the student's working copy of the lessons, created or brought up to date."""

from __future__ import annotations

import argparse


UPDATE_HELP = "create the working copy, or bring new lesson versions in without overwriting your work"
UPDATE_DESCRIPTION = ("First run: copy the lessons from COURSE into WORK. Later runs: add new lessons, update the "
                      "ones you never changed, and put a new version of a lesson you changed NEXT TO yours as "
                      "'NAME (updated DATE).ipynb' (yours is never overwritten).")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("lessons", help="the student's working copy of the lessons (labkit lessons update)")
    u = p.add_subparsers(dest="lessons_command", metavar="ACTION").add_parser(
        "update", help=UPDATE_HELP, description=UPDATE_DESCRIPTION)
    u.add_argument("--course", default="notebooks", help="the course's lessons (default notebooks)")
    u.add_argument("--work", default="work", help="your working copy (default work)")
    u.set_defaults(func=run_update)
    p.set_defaults(func=lambda args: p.print_help() or 2)


def run_update(args: argparse.Namespace) -> int:
    from labkit.lessons.workcopy import sync

    print(sync(args.course, args.work).message())
    return 0
