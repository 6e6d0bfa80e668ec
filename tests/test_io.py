"""Output paths checked before work and written atomically (issue #8 item 2)."""

import os
import stat

import pytest
from fs_state import tree_state

from mechppl.io import (
    OutputPathError,
    atomic_write,
    check_output_dir,
    check_output_file,
    write_text,
)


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


# --- outputs never replace what they don't own (issue #25 item 1) ---------------------------
# Run as root in CI: nothing here touches the real /dev; a stand-in "device" folder under
# tmp is made a pseudo file system by monkeypatching mechppl.io.PSEUDO_FS.


@pytest.fixture
def standin(tmp_path, monkeypatch):
    """tmp/fakedev/stdout (a stand-in for a device under a pseudo file system) and
    tmp/stdout -> fakedev/stdout, as /dev/stdout -> /proc/self/fd/1."""
    import mechppl.io

    dev = tmp_path / "fakedev"
    dev.mkdir()
    (dev / "stdout").write_bytes(b"the stand-in device\n")
    (tmp_path / "stdout").symlink_to(dev / "stdout")
    monkeypatch.setattr(mechppl.io, "PSEUDO_FS", (*mechppl.io.PSEUDO_FS, str(dev)))
    return tmp_path


def test_a_link_into_a_pseudo_file_system_is_refused_and_survives(standin):
    before = tree_state(standin)
    for p in (standin / "stdout", standin / "fakedev" / "stdout", standin / "fakedev" / "x"):
        with pytest.raises(OutputPathError, match="pseudo file system"):
            check_output_file(p, "--json")
    with pytest.raises(OutputPathError):  # the writer itself refuses the link, too
        with atomic_write(standin / "stdout") as tmp:
            tmp.write_text("{}")
    assert tree_state(standin) == before


def test_a_link_to_a_regular_file_is_refused_not_replaced(tmp_path):
    (tmp_path / "data.json").write_text("mine")
    (tmp_path / "out.json").symlink_to("data.json")
    before = tree_state(tmp_path)
    with pytest.raises(OutputPathError, match="symbolic link"):
        check_output_file(tmp_path / "out.json", "--json")
    with pytest.raises(OutputPathError, match="symbolic link"):
        write_text(tmp_path / "out.json", "{}")
    assert tree_state(tmp_path) == before


def test_the_temporary_file_goes_to_the_resolved_folder(tmp_path):
    """A path through a linked folder writes in the real folder; the link stays a link."""
    (tmp_path / "real").mkdir()
    (tmp_path / "via").symlink_to("real")
    assert check_output_file(tmp_path / "via" / "a.json") == tmp_path / "real" / "a.json"
    seen = []
    with atomic_write(tmp_path / "via" / "a.json") as tmp:
        seen.append(tmp.parent)
        tmp.write_text("x")
    assert seen == [tmp_path / "real"]
    assert os.path.islink(tmp_path / "via") and (tmp_path / "real" / "a.json").read_text() == "x"


def test_standard_stream_names_point_at_dash():
    for p in ("/dev/stdout", "/dev/stderr", "/dev/fd/1", "/proc/self/fd/1", "/dev/./stdout"):
        with pytest.raises(OutputPathError, match=r"write - for standard output"):
            check_output_file(p, "--json")


def test_fifo_refused(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(OutputPathError, match="FIFO"):
        check_output_file(tmp_path / "fifo")


def test_inputs_and_outputs_compared_by_inode(tmp_path, monkeypatch):
    from mechppl.io import check_distinct

    log = tmp_path / "door.json"
    log.write_text("{}")
    os.link(log, tmp_path / "hard.json")
    monkeypatch.chdir(tmp_path)
    for spelling in ("door.json", "./door.json", str(log), "sub/../door.json", "hard.json"):
        with pytest.raises(OutputPathError, match="the input LOG and --json"):
            check_distinct({"--json": spelling}, {"LOG": "door.json"})
    with pytest.raises(OutputPathError, match="--json and --log"):
        check_distinct({"--json": "new.json", "--log": "./new.json"})
    check_distinct({"--json": "other.json", "--plot": "other.png"}, {"LOG": "door.json"})


# --- disk full and other OS errors (issue #25 item 6) --------------------------------------


def test_too_little_free_space_refused_before_writing(tmp_path, monkeypatch):
    import collections
    import errno

    import mechppl.io
    from mechppl.io import write_bytes_checked

    (tmp_path / "results.nc").write_bytes(b"old")
    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(mechppl.io.shutil, "disk_usage", lambda p: usage(10**6, 10**6, 4096))
    with pytest.raises(OSError) as e:
        write_bytes_checked(tmp_path / "results.nc", b"x" * 10_000)
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(tmp_path / "results.nc")
    assert "[Errno 28]" in str(e.value) and "results.nc" in str(e.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.nc"]
    assert (tmp_path / "results.nc").read_bytes() == b"old"


def test_a_failing_write_names_the_target_not_the_temporary(tmp_path, monkeypatch):
    import errno

    target = tmp_path / "summary.json"
    with pytest.raises(OSError) as e:
        with atomic_write(target) as tmp:
            tmp.write_text("half")
            raise OSError(errno.ENOSPC, "No space left on device", str(tmp))
    assert str(e.value) == f"[Errno 28] No space left on device: '{target}'"
    assert list(tmp_path.iterdir()) == []


def test_write_netcdf_round_trips_and_fails_cleanly(tmp_path, monkeypatch):
    import errno

    import numpy as np
    import xarray as xr

    from mechppl.io import write_netcdf

    ds = xr.Dataset({"p": (("run", "step"), np.arange(12.0).reshape(3, 4))}, attrs={"a": "b"})
    write_netcdf(ds, tmp_path / "results.nc")
    with xr.open_dataset(tmp_path / "results.nc", engine="h5netcdf") as back:
        np.testing.assert_array_equal(back["p"].values, ds["p"].values)

    real_open = open

    def full_disk(path, mode="r", *a, **k):  # the disk fills while the bytes go out
        fh = real_open(path, mode, *a, **k)
        if "w" in mode and ".tmp" in str(path):

            class Full:
                def __enter__(self):
                    return self

                def __exit__(self, *exc):
                    fh.close()

                def write(self, data):
                    fh.write(bytes(data)[:100])
                    raise OSError(errno.ENOSPC, "No space left on device")

            return Full()
        return fh

    monkeypatch.setattr("builtins.open", full_disk)
    with pytest.raises(OSError) as e:
        write_netcdf(ds, tmp_path / "b" / "results.nc")
    monkeypatch.undo()
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(tmp_path / "b" / "results.nc")
    assert [p.name for p in (tmp_path / "b").iterdir()] == []  # nothing half-written


# --- studies own their folder (issue #25 item 4) --------------------------------------------


def test_a_second_lock_on_a_study_folder_is_refused_at_once(tmp_path):
    from mechppl.io import FolderBusyError, check_folder_free, own_folder

    ident = {"run": "x", "seed": 0}
    with own_folder(tmp_path / "s", ident):
        with pytest.raises(FolderBusyError, match="another study is running"):
            with own_folder(tmp_path / "s", ident):
                pass
        check_folder_free(tmp_path / "s", ident)  # the holder's own check (the runner's)
    with own_folder(tmp_path / "s", ident):  # released: the same run may go again
        (tmp_path / "s" / "table.md").write_text("t")
    check_folder_free(tmp_path / "s", ident)
    with pytest.raises(OutputPathError, match="holds another run .*seed 0 there, 1 here"):
        check_folder_free(tmp_path / "s", {**ident, "seed": 1})
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(OutputPathError, match="holds no run"):
        check_folder_free(tmp_path / "other", ident)
