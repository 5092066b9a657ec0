"""labkit.safefiles: refuse-existing, atomic writes, spreadsheet-safe cells, bounded reading."""

import json
import os

import pytest

from labkit import safefiles
from labkit.errors import DataFileError, ParameterError


def test_check_output_refuses_an_existing_file_and_names_force(tmp_path):
    f = tmp_path / "out.csv"
    assert safefiles.check_output(f) == f
    f.write_text("old")
    with pytest.raises(ParameterError, match=r"'.*out\.csv' already exists; pass --force"):
        safefiles.check_output(f)
    assert safefiles.check_output(f, force=True) == f
    with pytest.raises(ParameterError, match="is a folder"):
        safefiles.check_output(tmp_path, force=True)
    with pytest.raises(ParameterError, match="does not exist; create it first"):
        safefiles.check_output(tmp_path / "nope" / "x.csv")


def test_check_output_refuses_a_dangling_link(tmp_path):
    link = tmp_path / "l.csv"
    link.symlink_to(tmp_path / "missing")
    with pytest.raises(ParameterError, match="already exists"):
        safefiles.check_output(link)


def test_atomic_write_replaces_only_on_success(tmp_path):
    f = tmp_path / "g.csv"
    f.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with safefiles.atomic_write(f, force=True) as fh:
            fh.write("half a ne")
            raise KeyboardInterrupt
    assert f.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.csv"]  # no temporary file left
    with safefiles.atomic_write(f, force=True) as fh:
        fh.write("new")
    assert f.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.csv"]


def test_atomic_write_keeps_the_mode_of_the_replaced_file(tmp_path):
    f = tmp_path / "g.csv"
    f.write_text("old")
    os.chmod(f, 0o640)
    with safefiles.atomic_write(f, force=True) as fh:
        fh.write("new")
    assert (os.stat(f).st_mode & 0o777) == 0o640
    new = tmp_path / "n.csv"
    with safefiles.atomic_write(new) as fh:
        fh.write("x")
    mask = os.umask(0)
    os.umask(mask)
    assert (os.stat(new).st_mode & 0o777) == 0o666 & ~mask


def test_atomic_path_refuses_a_file_that_appeared_meanwhile(tmp_path):
    f = tmp_path / "k.json"
    with pytest.raises(ParameterError, match="appeared while"):
        with safefiles.atomic_path(f) as tmp:
            tmp.write_text("mine")
            f.write_text("someone else's")
    assert f.read_text() == "someone else's"


@pytest.mark.parametrize("text, safe", [
    ("=HYPERLINK(\"http://x/?\"&A1,\"click\")", "'=HYPERLINK(\"http://x/?\"&A1,\"click\")"),
    ("+cmd|' /C calc'!A0", "'+cmd|' /C calc'!A0"), ("-2+3", "'-2+3"), ("@SUM(A1)", "'@SUM(A1)"),
    ("\t=1", "'\t=1"), ("\r=1", "'\r=1"), ("ana", "ana"), ("pass: K 1.8", "pass: K 1.8"),
    ("-1.5", "-1.5"), ("+2e-3", "+2e-3"), ("", ""), ("a=b", "a=b"),
])
def test_sheet_cell_quotes_formula_starts_only(text, safe):
    assert safefiles.sheet_cell(text) == safe


def test_sheet_cell_numbers_stay_numbers():
    assert safefiles.sheet_cell(-3) == -3 and safefiles.sheet_cell(-0.5) == -0.5
    assert safefiles.sheet_cell(None) is None
    assert safefiles.sheet_row({"=k": "=v", "n": 1}) == {"'=k": "'=v", "n": 1}


def test_read_regular_refuses_fifo_device_folder_without_blocking(tmp_path):
    fifo = tmp_path / "p"
    os.mkfifo(fifo)
    with pytest.raises(DataFileError, match="FIFO"):
        safefiles.read_regular(fifo, max_bytes=10)
    with pytest.raises(DataFileError, match="device"):
        safefiles.read_regular("/dev/zero", max_bytes=10)
    with pytest.raises(DataFileError, match="folder"):
        safefiles.read_regular(tmp_path, max_bytes=10)
    with pytest.raises(DataFileError, match="does not exist"):
        safefiles.read_regular(tmp_path / "none", max_bytes=10)


def test_read_regular_size_limit(tmp_path):
    f = tmp_path / "big"
    f.write_bytes(b"x" * 101)
    with pytest.raises(DataFileError, match="over the"):
        safefiles.read_regular(f, max_bytes=100)
    assert safefiles.read_regular(f, max_bytes=101) == b"x" * 101


def test_read_regular_root_confinement_follows_links(tmp_path):
    root, outside = tmp_path / "root", tmp_path / "outside"
    root.mkdir()
    outside.mkdir()
    (outside / "secret").write_text("s")
    (root / "ok").write_text("o")
    (root / "link").symlink_to(outside / "secret")
    (root / "inner").symlink_to(root / "ok")
    (root / "dir").symlink_to(outside, target_is_directory=True)
    with pytest.raises(DataFileError, match="leads outside"):
        safefiles.read_regular(root / "link", max_bytes=10, root=root)
    with pytest.raises(DataFileError, match="leads outside"):
        safefiles.read_regular(root / "dir" / "secret", max_bytes=10, root=root)
    assert safefiles.read_regular(root / "inner", max_bytes=10, root=root) == b"o"
    assert safefiles.read_regular(root / ".." / "root" / "ok", max_bytes=10, root=root) == b"o"


def test_parse_json_depth_and_number_limits():
    assert safefiles.parse_json('{"a": [1, {"b": "[[[["}]}') == {"a": [1, {"b": "[[[["}]}
    assert safefiles.json_depth('{"a": [1, {"b": "[[[["}]}') == 3
    with pytest.raises(DataFileError, match="nests 200000 levels"):
        safefiles.parse_json("[" * 200_000)
    with pytest.raises(DataFileError, match="5000-character number"):
        safefiles.parse_json('{"K": ' + "9" * 5000 + "}")
    with pytest.raises(DataFileError, match="70-character number"):
        safefiles.parse_json("[0." + "1" * 68 + "]")
    with pytest.raises(DataFileError, match=r"not valid JSON .* line 1, column 2\); redo it"):
        safefiles.parse_json("{", hint="redo it")
    assert safefiles.parse_json(json.dumps([[[[1]]]]), max_depth=4) == [[[[1]]]]
    with pytest.raises(DataFileError, match="nests 5 levels"):
        safefiles.parse_json(json.dumps([[[[[1]]]]]), max_depth=4)


def test_load_json_reads_with_every_limit(tmp_path):
    f = tmp_path / "k.json"
    f.write_text('{"x": 1}')
    assert safefiles.load_json(f, max_bytes=100) == {"x": 1}
    f.write_bytes(b"\xff\xfe{}")
    with pytest.raises(DataFileError, match="not UTF-8"):
        safefiles.load_json(f, max_bytes=100)


# ------------------------------------------------------------------ issue 20: the one reader and writer
@pytest.mark.parametrize("make, words", [
    (os.mkfifo, r"is a FIFO \(named pipe\), not a regular file; labkit never replaces one, even with --force"),
    (os.mkdir, "is a folder"),
])
def test_a_fifo_or_folder_is_never_replaced_even_with_force(tmp_path, make, words):
    p = tmp_path / "out.csv"
    make(p)
    with pytest.raises(ParameterError, match=words):
        safefiles.check_output(p, force=True)
    with pytest.raises(ParameterError, match=words):
        with safefiles.atomic_write(p, force=True) as fh:
            fh.write("x")
    assert not p.is_file()


@pytest.mark.skipif(os.geteuid() != 0, reason="mknod needs root")
def test_a_device_is_never_replaced_even_with_force(tmp_path):
    import stat

    p = tmp_path / "null"
    os.mknod(p, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    with pytest.raises(ParameterError, match="is a device, not a regular file"):
        with safefiles.atomic_write(p, force=True) as fh:
            fh.write("x")
    assert stat.S_ISCHR(os.lstat(p).st_mode)


def test_a_named_link_to_a_regular_file_replaces_that_file_and_keeps_the_link(tmp_path):
    target = tmp_path / "real.csv"
    target.write_text("old")
    link = tmp_path / "latest.csv"
    link.symlink_to(target)
    with pytest.raises(ParameterError, match="already exists"):
        safefiles.check_output(link)
    with safefiles.atomic_write(link, force=True) as fh:
        fh.write("new")
    assert link.is_symlink() and target.read_text() == "new"
    with pytest.raises(ParameterError, match="does not write through a link it did not get from you"):
        safefiles.check_output(link, force=True, named=False)
    dangling = tmp_path / "d.csv"
    dangling.symlink_to(tmp_path / "nowhere" / "x.csv")
    with pytest.raises(ParameterError, match="a symbolic link to nothing"):
        safefiles.check_output(dangling, force=True)
    assert not (tmp_path / "nowhere").exists()


def test_writing_under_a_root_never_goes_through_a_linked_subfolder(tmp_path):
    root, outside = tmp_path / "work", tmp_path / "outside"
    root.mkdir()
    outside.mkdir()
    (root / "sub").symlink_to(outside, target_is_directory=True)
    with pytest.raises(ParameterError, match="linked subfolder"):
        safefiles.write_bytes(root / "sub" / "x.txt", b"x", force=True, root=root)
    (root / "notes.txt").symlink_to(outside / "victim.txt")
    with pytest.raises(ParameterError, match="symbolic link"):
        safefiles.write_bytes(root / "notes.txt", b"x", force=True, named=False, root=root)
    safefiles.write_bytes(root / "new" / "deep" / "y.txt", b"y", root=root)     # missing folders are made
    assert (root / "new" / "deep" / "y.txt").read_bytes() == b"y"
    assert list(outside.iterdir()) == []
    with pytest.raises(ParameterError, match="is not inside"):
        safefiles.write_bytes(tmp_path / "elsewhere.txt", b"z", root=root)


def test_write_new_never_replaces_and_leaves_no_temporary_file(tmp_path):
    fd = os.open(tmp_path, os.O_RDONLY)
    try:
        safefiles.write_new(fd, "a.csv", b"one", mode=0o600)
        with pytest.raises(FileExistsError):
            safefiles.write_new(fd, "a.csv", b"two")
        (tmp_path / "l.csv").symlink_to(tmp_path / "victim")
        with pytest.raises(FileExistsError):
            safefiles.write_new(fd, "l.csv", b"x")
    finally:
        os.close(fd)
    assert (tmp_path / "a.csv").read_bytes() == b"one" and not (tmp_path / "victim").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "l.csv"]


def test_a_folder_is_written_whole_or_left_marked_under_a_hidden_name(tmp_path):
    out = tmp_path / "subs"
    with pytest.raises(KeyboardInterrupt):
        with safefiles.atomic_folder(out) as tmp:
            (tmp / "s01").mkdir()
            assert safefiles.folder_status(tmp) == "incomplete"
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []                       # nothing half-written, nothing left
    with safefiles.atomic_folder(out) as tmp:
        (tmp / "s01").mkdir()
    assert (out / "s01").is_dir() and safefiles.folder_status(out) == "complete"
    with pytest.raises(ParameterError, match="exists and is not an empty folder"):
        with safefiles.atomic_folder(out):
            pass


@pytest.mark.parametrize("doc, schema, words", [
    ({"a": 1}, {"a": str}, "'a' must be text, got int 1"),
    ({"a": True}, {"a": int}, "'a' must be a whole number, got true/false"),
    ({"a": 1.5}, {"a": int}, "must be a whole number, got float"),
    ({}, {"a": str}, "the top level has no 'a'"),
    ([1], {"a": str}, "the top level must be an object, got list"),
    ({"f": {"x": {"sha256": 3}}}, {"f": {...: {"sha256": str}}}, "'f'\\['x'\\].sha256 must be text"),
    ({"l": [1, "a"]}, {"l": [int]}, "'l'\\[1\\] must be a whole number, got str"),
])
def test_check_schema_names_the_place_and_the_type(doc, schema, words):
    with pytest.raises(DataFileError, match=words):
        safefiles.check_schema(doc, schema, "f.json")


def test_check_schema_accepts_what_it_describes():
    safefiles.check_schema({"a": "x", "n": 2, "x": 1.5, "opt?": 1, "m": {"k": {"s": "v"}}},
                           {"a": str, "n": int, "x": float, "z?": str, "m": {...: {"s": str}}}, "f.json")


def test_csv_rows_refuse_a_long_cell_too_many_rows_or_cells_naming_the_line():
    with pytest.raises(DataFileError, match="line 3: a cell is longer than 131,072 characters"):
        list(safefiles.csv_rows("a\nb\n" + "x" * 200_000 + "\n", "c.csv"))
    with pytest.raises(DataFileError, match="more than 2 rows"):
        list(safefiles.csv_rows("a\nb\nc\n", "c.csv", max_rows=2))
    with pytest.raises(DataFileError, match="line 1 has 3 cells, over the limit of 2"):
        list(safefiles.csv_rows("a,b,c\n", "c.csv", max_cols=2))
    assert list(safefiles.csv_rows('q\n"two\nlines"\n', "c.csv")) == [(1, ["q"]), (3, ["two\nlines"])]  # (where it ends)


def test_read_at_refuses_links_fifos_and_oversized_files(tmp_path):
    (tmp_path / "ok").write_bytes(b"12345")
    (tmp_path / "l").symlink_to(tmp_path / "ok")
    os.mkfifo(tmp_path / "p")
    fd = os.open(tmp_path, os.O_RDONLY)
    try:
        assert safefiles.read_at(fd, "ok", 10) == b"12345"
        for name, words in (("l", "symbolic link"), ("p", "FIFO"), ("ok", "over the 4 bytes limit")):
            with pytest.raises(safefiles.UnsafePath, match=words):
                safefiles.read_at(fd, name, 4)
    finally:
        os.close(fd)


def test_a_hard_link_outside_is_seen(tmp_path):
    inside, outside = tmp_path / "in", tmp_path / "out"
    inside.mkdir()
    outside.mkdir()
    (inside / "a").write_text("x")
    assert not safefiles.hard_linked_outside(inside / "a", inside)
    os.link(inside / "a", inside / "b")                          # both names inside: fine
    assert not safefiles.hard_linked_outside(inside / "a", inside)
    os.link(inside / "a", outside / "c")
    assert safefiles.hard_linked_outside(inside / "a", inside)


def test_a_recording_replacing_a_file_keeps_it_until_closed(tmp_path):
    old = tmp_path / "r.csv"
    old.write_text("old")
    fh, pending = safefiles.open_recording(old, force=True)
    fh.write("new")
    fh.close()
    assert old.read_text() == "old"
    safefiles.finish_recording(pending)
    assert old.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["r.csv"]
    os.mkfifo(tmp_path / "p.csv")
    with pytest.raises(ParameterError, match="FIFO"):
        safefiles.open_recording(tmp_path / "p.csv", force=True)


def test_a_writer_killed_mid_write_leaves_no_temporary_file(tmp_path):
    """atomic_write's temporary file has no name while it is written (O_TMPFILE): a process killed
    (SIGKILL: no finally runs) in the middle leaves the folder as it was, the old file intact."""
    import os
    import signal

    from labkit import safefiles

    old = tmp_path / "old.csv"
    old.write_text("t,u\n0,1\n")
    pid = os.fork()
    if pid == 0:                                  # the child: killed inside the block
        with safefiles.atomic_write(old, force=True) as fh:
            fh.write("t,u\n" + "0,2\n" * 1000)
            fh.flush()
            os.kill(os.getpid(), signal.SIGKILL)
        os._exit(0)                               # pragma: no cover - never reached
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]
    assert old.read_text() == "t,u\n0,1\n"
    with safefiles.atomic_write(old, force=True) as fh:   # and a run that ends replaces it whole
        fh.write("t,u\n0,3\n")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]
    assert old.read_text() == "t,u\n0,3\n"
