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
