"""Output paths checked before work and written atomically (issue #8 item 2)."""

import os
import stat

import pytest

from mechppl.io import OutputPathError, atomic_write, check_output_dir, check_output_file


def test_file_paths(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert check_output_file(tmp_path / "new" / "a.json") == tmp_path / "new" / "a.json"
    for bad in ("", " ", ".", str(tmp_path), str(afile / "sub.json"), "/proc/x.json"):
        with pytest.raises(OutputPathError):
            check_output_file(bad)


def test_dir_paths(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    for bad in ("", "  ", str(afile), str(afile / "sub"), "/proc/x"):
        with pytest.raises(OutputPathError):
            check_output_dir(bad)


def test_symlink_loop_is_a_user_error(tmp_path):
    loop = tmp_path / "loop"
    os.symlink(loop, loop)
    with pytest.raises(OutputPathError):
        check_output_file(loop / "x.json")


def test_atomic_write_leaves_nothing_on_failure_and_follows_umask(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]
    umask = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "new.png") as tmp:
            assert tmp.suffix == ".png"
            tmp.write_bytes(b"png")
    finally:
        os.umask(umask)
    mode = stat.S_IMODE((tmp_path / "new.png").stat().st_mode)
    assert mode == 0o644
