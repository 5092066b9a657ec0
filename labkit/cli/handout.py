"""``labkit class handout`` / ``labkit class collect``: a class's mystery files out, results in."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "class",
        help="hand out each student's mystery file, collect their results for `labkit grade`",
        description="Instructor commands for a whole class (a class hub's /home, or one folder per student).",
    )
    csub = p.add_subparsers(dest="class_command", metavar="ACTION")
    h = csub.add_parser(
        "handout",
        help="write each student's own mystery file into their space, the answer keys into yours",
        description="For every student of CLASS.csv (a 'student_id' column) write OUT/<id>/work/mystery/<id>.csv "
                    "(`labkit mystery` with the student's own seed), owned by and readable by that student "
                    "only; the answer keys go to KEYS_DIR (mode 0700). A student who already has a mystery "
                    "file keeps it.",
    )
    h.add_argument("class_csv", metavar="CLASS.csv", help="class list with a 'student_id' column")
    h.add_argument("--out", required=True, metavar="DIR", help="the students' spaces: /home on the hub, or a folder")
    h.add_argument("--keys", required=True, metavar="KEYS_DIR", help="your answer-key folder (not a student's)")
    h.add_argument("--seed", type=int, default=None,
                   help="class seed (default: random, saved in KEYS_DIR/handout.json)")
    h.add_argument("--effect", default="random", help="effect to hide (default: random per student)")
    h.set_defaults(func=run_handout)
    c = csub.add_parser(
        "collect",
        help="copy each student's results.json and the data files it names, for `labkit grade`",
        description="Copy FROM/<id>/work/results.json and exactly the data files it names (regular files, "
                    "links not followed, size-limited) into OUT/<id>/, the layout `labkit grade` reads. FROM "
                    "may also be an nbgrader course folder (submitted/<id>/<assignment>/).",
    )
    c.add_argument("--from", dest="src", required=True, metavar="DIR", help="the students' spaces, or an nbgrader course folder")
    c.add_argument("--out", required=True, metavar="SUBMISSIONS", help="new folder to write")
    c.add_argument("--class", dest="class_csv", default=None, metavar="CLASS.csv",
                   help="class list: every listed student gets a folder (default: every folder with results)")
    c.add_argument("--work", default="work", help="working-copy folder in a student's space (default work)")
    c.add_argument("--assignment", default=None, help="nbgrader assignment (if more than one was submitted)")
    c.set_defaults(func=run_collect)
    p.set_defaults(func=lambda args: p.print_help() or 2)


def run_handout(args: argparse.Namespace) -> int:
    from labkit.errors import ParameterError
    from labkit.instructor.handout import handout

    if args.seed is not None:
        from labkit.cli.args import count

        count("--seed", args.seed, 0, 2**31 - 1)
    args.on_interrupt = (f"the students handed out so far have their files; {args.keys}/handout.json says "
                         "'incomplete': run the same command again to finish")
    report = handout(args.class_csv, args.out, args.keys, class_seed=args.seed, effect=args.effect)
    print(report.message())
    if report.failed:
        sid, why = next(iter(report.failed.items()))
        n = len(report.failed)
        raise ParameterError(f"{n} student(s) not handed out (the others were), first {sid!r}: {why}; "
                             "fix that and run the same command again (nothing handed out is replaced).")
    return 0


def run_collect(args: argparse.Namespace) -> int:
    from labkit.instructor.handout import collect

    args.on_interrupt = f"{args.out} was not created (nothing half-collected is left under that name)"
    print(collect(args.src, args.out, class_csv=args.class_csv, work=args.work, assignment=args.assignment).message())
    return 0
