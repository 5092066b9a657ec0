"""`labkit class handout` / `collect`: each student's own mystery file, keys kept from students,
exactly the named files collected (no links followed), and the result graded by `labkit grade`.

The permission tests run as real throwaway system users (created and deleted here; needs root)."""

import csv
import json
import os
import pwd
import shutil
import stat
import subprocess
import tempfile
from pathlib import Path

import pytest

from hub_harness import load_run_hub
from labkit.cli import main
from labkit.errors import DataFileError, ParameterError
from labkit.instructor import classroom, results
from labkit.instructor.grading import grade
from labkit.instructor.handout import collect, handout, read_class_list, student_seed

SMALL = {"n_samples": 400}       # mystery files of 400 samples: quick, same code path


def class_csv(path: Path, ids) -> Path:
    path.write_text("student_id,name\n" + "".join(f"{i},Name {i}\n" for i in ids))
    return path


def test_class_list_is_checked(tmp_path):
    assert read_class_list(class_csv(tmp_path / "c.csv", ["s01-ana", "s02_bo"])) == ["s01-ana", "s02_bo"]
    for bad, match in ((["../etc"], "not a valid user name"), (["Ana"], "not a valid user name"),
                       (["s1", "s1"], "appears twice"), ([], "lists no students")):
        with pytest.raises(DataFileError, match=match):
            read_class_list(class_csv(tmp_path / "c.csv", bad))
    (tmp_path / "n.csv").write_text("name\nana\n")
    with pytest.raises(DataFileError, match="no 'student_id' column"):
        read_class_list(tmp_path / "n.csv")


def test_handout_gives_each_student_their_own_file_and_keeps_the_keys(tmp_path):
    ids = ["s01", "s02", "s03"]
    out, keys = tmp_path / "class", tmp_path / "instructor" / "keys"
    out.mkdir()
    rep = handout(class_csv(tmp_path / "c.csv", ids), out, keys, class_seed=7, **SMALL)
    assert sorted(rep.written) == ids
    files = {sid: out / sid / "work" / "mystery" / f"{sid}.csv" for sid in ids}
    assert len({f.read_bytes() for f in files.values()}) == 3                 # one file each
    for sid, f in files.items():
        key = json.loads((keys / f"{sid}.key.json").read_text())
        assert key["sha256"] == results.sha256_file(f) and key["seed"] == student_seed(7, sid)
        assert stat.S_IMODE(f.stat().st_mode) == 0o600
        assert not list((out / sid).rglob("*.json"))                         # no key in a student's space
    assert stat.S_IMODE(keys.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(k.stat().st_mode) == 0o600 for k in keys.iterdir())
    assert json.loads((keys / "handout.json").read_text())["class_seed"] == 7
    # the same class seed gives the same files; a second handout overwrites nothing
    out2 = tmp_path / "again"
    out2.mkdir()
    handout(tmp_path / "c.csv", out2, tmp_path / "k2", class_seed=7, **SMALL)
    assert (out2 / "s02/work/mystery/s02.csv").read_bytes() == files["s02"].read_bytes()
    before = files["s01"].read_bytes()
    rep = handout(tmp_path / "c.csv", out, keys, class_seed=8, **SMALL)
    assert not rep.written and sorted(rep.kept) == ids and files["s01"].read_bytes() == before
    with pytest.raises(ParameterError, match="inside student 's01'"):
        handout(tmp_path / "c.csv", out, out / "s01" / "keys")


def test_handout_does_not_follow_a_students_link(tmp_path):
    out = tmp_path / "class"
    (out / "s01" / "work").mkdir(parents=True)
    victim = tmp_path / "victim"
    victim.mkdir()
    (out / "s01" / "work" / "mystery").symlink_to(victim)
    rep = handout(class_csv(tmp_path / "c.csv", ["s01", "s02"]), out, tmp_path / "keys", class_seed=1, **SMALL)
    assert not list(victim.iterdir())
    # the bad folder is s01's line in the report; the rest of the class is handed out
    assert list(rep.failed) == ["s01"] and "not followed" in rep.failed["s01"] and list(rep.written) == ["s02"]
    assert not (tmp_path / "keys" / "s01.key.json").exists()
    assert json.loads((tmp_path / "keys" / "handout.json").read_text())["status"] == "incomplete"


def do_lesson_03(folder: Path, sid: str, seed: int) -> None:
    """The student records the step and exports lesson 03 (as notebook 03 does)."""
    from labkit.motor.params import lab_motor

    classroom.lesson_03_04(classroom.Student(sid, folder, seed, kit=lab_motor()), None)
    doc = json.loads((folder / "results.json").read_text())
    doc["student_id"] = sid
    (folder / "results.json").write_text(json.dumps(doc))


def test_collect_copies_exactly_the_named_files_and_grade_reads_them(tmp_path):
    ids = ["s01", "s02", "s03", "s04", "s05"]
    src = tmp_path / "class"
    secret = tmp_path / "secret.txt"
    secret.write_text("instructor only")
    for k, sid in enumerate(ids[:3]):
        do_lesson_03(src / sid / "work", sid, k)
    w1, w2 = src / "s01" / "work", src / "s02" / "work"
    (w1 / "notes.txt").write_text("not named in results.json")          # not collected
    # s02 tries to make the instructor copy other files: a link, paths leaving the folder, a FIFO
    doc = json.loads((w2 / "results.json").read_text())
    doc["lessons"]["02-inertia"] = {"values": {}, "data_files": [
        {"path": "runs/link.csv", "sha256": "0"}, {"path": "../../../secret.txt", "sha256": "0"},
        {"path": str(secret), "sha256": "0"}, {"path": "runs/fifo", "sha256": "0"},
        {"path": "runs/big.csv", "sha256": "0"}]}
    (w2 / "results.json").write_text(json.dumps(doc))
    (w2 / "runs" / "link.csv").symlink_to(secret)
    os.mkfifo(w2 / "runs" / "fifo")
    (w2 / "runs" / "big.csv").write_bytes(b"0" * 300_000)
    # s03's results file is a link to someone else's
    (src / "s03" / "work" / "results.json").unlink()
    (src / "s03" / "work" / "results.json").symlink_to(w1 / "results.json")
    # s05's working copy is a link to s01's
    (src / "s05").mkdir()
    (src / "s05" / "work").symlink_to(w1)
    subs = tmp_path / "submissions"
    rep = collect(src, subs, class_csv=class_csv(tmp_path / "c.csv", ids), max_file=200_000)
    assert sorted(p.relative_to(subs).as_posix() for p in subs.rglob("*") if p.is_file()) == [
        ".labkit-status", "s01/results.json", "s01/runs/step-03.csv", "s02/results.json", "s02/runs/step-03.csv"]
    assert (subs / ".labkit-status").read_text().startswith("# status: complete")
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []   # no temporary folder left
    notes = {s.student_id: " | ".join(s.notes) for s in rep.students}
    for rel, why in (("runs/link.csv", "symbolic link"), ("../../../secret.txt", "leaves the submission folder"),
                     (str(secret), "leaves the submission folder"), ("runs/fifo", "not a regular file"),
                     ("runs/big.csv", "limit")):
        assert f"data file {rel!r} refused: " in notes["s02"] and why in notes["s02"].split(f"{rel!r} refused: ")[1], rel
    assert sorted(p.name for p in tmp_path.rglob("secret.txt")) == ["secret.txt"]   # no copy anywhere
    assert "symbolic link" in notes["s03"] and "no space" in notes["s04"] and "work refused" in notes["s05"]
    assert (subs / "s04").is_dir()                                       # listed, so graded as missing
    g = grade(subs, lessons=["03-step-test"])
    rows = {s.folder: s for s in g.students}
    assert rows["s01"].student_id == "s01" and all(o.passed for o in rows["s01"].outcomes.values())
    assert all(o.passed for o in rows["s02"].outcomes.values())
    assert not any(o.passed for o in rows["s03"].outcomes.values())
    with pytest.raises(ParameterError, match="not empty"):
        collect(src, subs)


def test_collect_reads_nbgrader_submitted_layout(tmp_path):
    course = tmp_path / "nbgrader-course"
    for k, sid in enumerate(["ana", "bo"]):
        do_lesson_03(course / "submitted" / sid / "lab03", sid, 10 + k)
    rep = collect(course, tmp_path / "subs")
    assert rep.layout == "nbgrader" and [s.student_id for s in rep.students] == ["ana", "bo"]
    g = grade(tmp_path / "subs", lessons=["03-step-test"])
    assert [s.student_id for s in g.students] == ["ana", "bo"]
    assert all(o.passed for s in g.students for o in s.outcomes.values())
    (course / "submitted" / "ana" / "lab04").mkdir()
    with pytest.raises(ParameterError, match="--assignment"):
        collect(course, tmp_path / "subs2")
    assert len(collect(course, tmp_path / "subs3", assignment="lab03").students) == 2


def test_cli_mistakes_are_one_line(tmp_path, capsys):
    assert main(["class", "handout", str(tmp_path / "none.csv"), "--out", str(tmp_path), "--keys",
                 str(tmp_path / "k")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]
    (tmp_path / "subs").mkdir()
    (tmp_path / "subs" / "x").write_text("old")
    assert main(["class", "collect", "--from", str(tmp_path), "--out", str(tmp_path / "subs")]) == 2
    assert "not empty" in capsys.readouterr().err


# --- as real students ----------------------------------------------------------------------
needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="creates system users: run as root (CI does)")


@pytest.fixture
def two_students():
    run_hub = load_run_hub()
    base = Path(tempfile.mkdtemp(prefix="labkit-handout-"))
    os.chmod(base, 0o755)
    tag = os.urandom(3).hex()
    names = [f"lk{tag}-a", f"lk{tag}-b"]
    (base / "home").mkdir(mode=0o755)
    made = []
    try:
        for n in names:
            made.append(n)
            run_hub.create_student(n, base / "home")
        yield base, names
    finally:
        for n in made:
            run_hub.remove_student(n)
        shutil.rmtree(base, ignore_errors=True)
        assert not [n for n in made if _exists(n)], "test users left behind"


def _exists(name: str) -> bool:
    try:
        pwd.getpwnam(name)
        return True
    except KeyError:
        return False


def as_user(name: str, *cmd: str) -> subprocess.CompletedProcess:
    u = pwd.getpwnam(name)
    env = {"HOME": u.pw_dir, "PATH": "/usr/bin:/bin", "LANG": "C.UTF-8", "MPLBACKEND": "Agg"}
    return subprocess.run(list(cmd), user=u.pw_uid, group=u.pw_gid, extra_groups=[], capture_output=True, text=True,
                          cwd="/", env=env)


@needs_root
def test_students_cannot_read_each_other_or_the_keys(two_students):
    base, (a, b) = two_students
    homes, keys = base / "home", base / "instructor" / "keys"
    handout(class_csv(base / "class.csv", [a, b]), homes, keys, class_seed=3, **SMALL)
    mine, theirs = homes / a / "work/mystery" / f"{a}.csv", homes / b / "work/mystery" / f"{b}.csv"
    assert mine.stat().st_uid == pwd.getpwnam(a).pw_uid                   # the student's own file
    assert as_user(a, "cat", str(mine)).returncode == 0
    for target in (theirs, keys / f"{a}.key.json", keys / "handout.json"):
        r = as_user(a, "cat", str(target))
        assert r.returncode != 0 and "Permission denied" in r.stderr, target
    for folder in (keys, homes / b):
        r = as_user(a, "ls", str(folder))
        assert r.returncode != 0 and "Permission denied" in r.stderr, folder
    # the student cannot plant a key in their own space to fool the instructor either: keys are
    # matched by content (AnswerKeys), and collect copies only what results.json names
    r = as_user(a, "sh", "-c", f"echo x > {homes / b / 'work' / 'planted'}")
    assert r.returncode != 0


@needs_root
def test_a_space_made_by_handout_belongs_to_the_student(two_students):
    base, (a, b) = two_students
    out = base / "not-yet-homes"
    out.mkdir()
    handout(class_csv(base / "class.csv", [a]), out, base / "keys", class_seed=1, **SMALL)
    u = pwd.getpwnam(a)
    assert {(p.stat().st_uid, p.stat().st_gid) for p in [out / a, *(out / a).rglob("*")]} == {(u.pw_uid, u.pw_gid)}
    assert as_user(a, "cat", str(out / a / "work/mystery" / f"{a}.csv")).returncode == 0


@needs_root
def test_collect_refuses_files_the_student_does_not_own(two_students):
    base, (a, b) = two_students
    homes = base / "home"
    work = homes / a / "work"
    do_lesson_03(work, a, 1)
    u = pwd.getpwnam(a)
    for p in [work, *work.rglob("*")]:
        os.chown(p, u.pw_uid, u.pw_gid)
    secret = base / "root-only.csv"
    secret.write_text("t,u,omega\n")
    doc = json.loads((work / "results.json").read_text())
    doc["lessons"]["02-inertia"] = {"values": {}, "data_files": [{"path": "runs/hard.csv", "sha256": "0"}]}
    (work / "results.json").write_text(json.dumps(doc))
    os.chown(work / "results.json", u.pw_uid, u.pw_gid)
    os.link(secret, work / "runs" / "hard.csv")            # a hard link to a file that is not theirs
    rep = collect(homes, base / "subs", class_csv=class_csv(base / "class.csv", [a]))
    assert "does not belong to the student" in " ".join(rep.students[0].notes)
    assert not (base / "subs" / a / "runs" / "hard.csv").exists()
    assert (base / "subs" / a / "runs" / "step-03.csv").is_file()
    with open(base / "subs" / a / "results.json") as f:
        assert json.load(f)["student_id"] == a


def test_grades_csv_from_a_collection(tmp_path):
    """collect -> `labkit grade` (the command) gives one row per listed student."""
    src = tmp_path / "class"
    do_lesson_03(src / "s01" / "work", "s01", 4)
    assert main(["class", "collect", "--from", str(src), "--out", str(tmp_path / "subs"),
                 "--class", str(class_csv(tmp_path / "c.csv", ["s01", "s02"]))]) == 0
    assert main(["grade", str(tmp_path / "subs"), "--lessons", "03-step-test", "--out",
                 str(tmp_path / "grades.csv")]) == 0
    rows = {r["folder"]: r for r in csv.DictReader(open(tmp_path / "grades.csv"))}
    assert rows["s01"]["score"] == "2/2" and rows["s02"]["score"] == "0/2"


@needs_root
def test_a_student_running_the_instructor_commands_gets_nothing(two_students):
    """Run as student a (with the hub's labkit): b's files stay unreadable, and the answer is one line."""
    base, (a, b) = two_students
    homes = base / "home"
    do_lesson_03(homes / b / "work", b, 2)
    u = pwd.getpwnam(b)
    for p in [homes / b / "work", *(homes / b / "work").rglob("*")]:
        os.chown(p, u.pw_uid, u.pw_gid)
    labkit = str(Path(__file__).resolve().parents[1] / "deploy" / "hub" / "venv" / "bin" / "labkit")
    assert os.access(labkit, os.X_OK), "the hub's venv is missing: run `make hub-deps`"
    csv_path = class_csv(base / "class.csv", [a, b])
    os.chmod(csv_path, 0o644)
    out = homes / a / "stolen"         # into a's own space: refused (a could change the class's submissions)
    r = as_user(a, labkit, "class", "collect", "--from", str(homes), "--out", str(out), "--class", str(csv_path))
    assert r.returncode == 2 and "inside the space of student" in r.stderr and not out.exists(), r.stderr
    area = base / "a-area"             # a folder of a's own outside every student's space
    area.mkdir()
    os.chown(area, pwd.getpwnam(a).pw_uid, pwd.getpwnam(a).pw_gid)
    out = area / "stolen"
    r = as_user(a, labkit, "class", "collect", "--from", str(homes), "--out", str(out), "--class", str(csv_path))
    assert r.returncode == 0, r.stderr
    assert f"{b}: cannot read their files (Permission denied)" in r.stdout
    assert not list((out / b).iterdir())
    only_b = class_csv(base / "b.csv", [b])
    os.chmod(only_b, 0o644)
    r = as_user(a, labkit, "class", "handout", str(only_b), "--out", str(homes), "--keys", str(homes / a / "k"))
    assert r.returncode == 2 and "is inside --out" in r.stderr          # keys in the students' space: refused
    r = as_user(a, labkit, "class", "handout", str(only_b), "--out", str(homes), "--keys", str(area / "k"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Permission denied" in r.stderr
    assert not (homes / b / "work" / "mystery").exists()


@needs_root
def test_the_hub_refuses_homes_other_students_can_read(two_students):
    base, (a, b) = two_students
    run_hub = load_run_hub()
    assert run_hub.exposed_homes([a, b]) == []
    os.chmod(base / "home" / b, 0o755)          # Debian's default for useradd homes
    assert run_hub.exposed_homes([a, b]) == [b]


def test_an_interrupted_handout_stays_marked_incomplete_and_grade_refuses_its_keys(tmp_path, monkeypatch, capsys):
    """Ctrl-C (or a kill) in the middle of a class: handout.json says 'incomplete', so the keys of a half
    handout are not used without a word; running the handout again completes it."""
    from labkit.discovery import mystery

    ids = ["s01", "s02", "s03"]
    out, keys = tmp_path / "class", tmp_path / "keys"
    out.mkdir()
    real, calls = mystery.write_mystery, []

    def interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(mystery, "write_mystery", interrupted)
    with pytest.raises(KeyboardInterrupt):
        handout(class_csv(tmp_path / "c.csv", ids), out, keys, class_seed=5, **SMALL)
    assert json.loads((keys / "handout.json").read_text())["status"] == "incomplete"
    classroom.do_lessons(tmp_path / "subs" / "s01", "s01", seed=1, keys_dir=tmp_path / "k2", diagnose=False)
    assert main(["grade", str(tmp_path / "subs"), "--key", str(keys), "--lessons", "02-inertia", "--quiet",
                 "--out", str(tmp_path / "g.csv")]) == 2
    assert "did not finish (handout.json says 'incomplete')" in capsys.readouterr().err
    monkeypatch.setattr(mystery, "write_mystery", real)
    rep = handout(tmp_path / "c.csv", out, keys, class_seed=5, **SMALL)
    assert sorted(rep.written) == ["s02", "s03"] and list(rep.kept) == ["s01"]
    assert json.loads((keys / "handout.json").read_text())["status"] == "complete"
