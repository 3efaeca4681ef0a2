"""twin.atomic: the destination is old or new, never partial; nothing is left behind; mode 0644."""

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from twin.atomic import atomic_path, write_json_atomic, write_text_atomic


class Boom(Exception):
    pass


def names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("old\n")
    with atomic_path(path) as tmp:
        assert tmp.parent == tmp_path and tmp != path and tmp.exists()
        tmp.write_text("new\n")
        assert path.read_text() == "old\n"  # nothing visible until the block ends
    assert path.read_text() == "new\n"
    assert names(tmp_path) == ["out.txt"]


def test_writer_raising_midway_keeps_the_old_file(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("old\n")
    with pytest.raises(Boom), atomic_path(path) as tmp:
        with open(tmp, "w") as handle:
            handle.write("half of the ne")
            handle.flush()
        raise Boom
    assert path.read_text() == "old\n"
    assert names(tmp_path) == ["out.txt"]


def test_writer_raising_with_no_previous_file_leaves_nothing(tmp_path):
    with pytest.raises(Boom), atomic_path(tmp_path / "out.txt") as tmp:
        tmp.write_text("partial")
        raise Boom
    assert names(tmp_path) == []


def test_json_that_cannot_be_encoded_keeps_the_old_file(tmp_path):
    path = write_json_atomic(tmp_path / "r.json", {"a": 1})
    with pytest.raises(TypeError):
        write_json_atomic(path, {"a": object()})
    assert json.loads(path.read_text()) == {"a": 1}
    assert names(tmp_path) == ["r.json"]


def test_killed_writer_leaves_old_content(tmp_path):
    """A process that dies mid-write (os._exit: no cleanup at all) cannot tear the destination."""
    path = tmp_path / "out.txt"
    path.write_text("old\n")
    script = ("import os, sys\nfrom twin.atomic import atomic_path\n"
              "with atomic_path(sys.argv[1]) as tmp:\n"
              "    tmp.write_text('half')\n"
              "    os._exit(9)\n")
    result = subprocess.run([sys.executable, "-c", script, str(path)], timeout=30)
    assert result.returncode == 9
    assert path.read_text() == "old\n"


def test_mode_is_0644_whatever_the_umask(tmp_path):
    old_umask = os.umask(0o077)
    try:
        path = write_text_atomic(tmp_path / "out.txt", "x")
    finally:
        os.umask(old_umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_parent_folders_are_created(tmp_path):
    path = write_text_atomic(tmp_path / "a" / "b" / "out.txt", "héllo\n")
    assert path.read_text(encoding="utf-8") == "héllo\n"


def test_temporary_keeps_the_suffix_for_writers_that_go_by_extension(tmp_path):
    with atomic_path(tmp_path / "plot.png", suffix=".png") as tmp:
        assert tmp.name.endswith(".png") and tmp.name.startswith(".plot.png.")
        tmp.write_bytes(b"png")
    assert (tmp_path / "plot.png").read_bytes() == b"png"


def test_json_text_has_the_indent_and_a_final_newline(tmp_path):
    path = write_json_atomic(tmp_path / "r.json", {"a": [1, 2]}, indent=1)
    assert path.read_text() == '{\n "a": [\n  1,\n  2\n ]\n}\n'


def test_fsync_is_done_by_default_and_skipped_on_request(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd)))
    write_text_atomic(tmp_path / "a.txt", "a")
    assert len(synced) == 1
    write_text_atomic(tmp_path / "b.txt", "b", fsync=False)
    assert len(synced) == 1
