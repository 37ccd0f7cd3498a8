"""check_writable: every reason a file cannot be written is one line naming the path, and nothing is written."""

import errno
import os
import pathlib

import pytest

from ebapf_sim import fileio
from ebapf_sim.fileio import UnwritablePathError, check_writable


def refuse_writes_to(monkeypatch, path):
    """Make ``os.access`` deny writing to ``path`` (root may write anywhere, so chmod alone proves nothing)."""
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if pathlib.Path(p) == path and mode & os.W_OK
                        else real(p, mode))


def test_writable_paths_are_returned_unchanged(tmp_path, monkeypatch):
    (tmp_path / "old.csv").write_text("kept")
    assert check_writable(tmp_path / "new.csv") == tmp_path / "new.csv"
    assert check_writable(str(tmp_path / "old.csv")) == tmp_path / "old.csv"
    monkeypatch.chdir(tmp_path)
    assert check_writable("here.csv") == pathlib.Path("here.csv")  # parent "." is the current directory
    assert check_writable("~x.csv") == pathlib.Path("~x.csv")  # no expansion
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]  # nothing created
    assert (tmp_path / "old.csv").read_text() == "kept"


def test_each_unwritable_path_names_its_reason(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("")
    (tmp_path / "ro").mkdir()
    (tmp_path / "locked.csv").write_text("")
    refuse_writes_to(monkeypatch, tmp_path / "ro")
    cases = {tmp_path: "is a directory", tmp_path / "missing" / "x.csv": "directory .*missing does not exist",
             tmp_path / "file" / "x.csv": "file is not a directory", tmp_path / "ro" / "x.csv": "ro is not writable"}
    for bad, why in cases.items():
        with pytest.raises(UnwritablePathError, match=why) as info:
            check_writable(bad)
        assert str(info.value).startswith(f"{bad}: ") and "\n" not in str(info.value)
    refuse_writes_to(monkeypatch, tmp_path / "locked.csv")
    with pytest.raises(UnwritablePathError, match="locked.csv: file is not writable"):
        check_writable(tmp_path / "locked.csv")
    assert isinstance(UnwritablePathError("x"), ValueError)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_neither_an_output_nor_a_world_and_nothing_waits_for_it(tmp_path):
    """Opening a FIFO waits for the other end: refused at once, on both sides."""
    from ebapf_sim.world import WorldError, load_world

    fifo = tmp_path / "f.toml"
    os.mkfifo(fifo)
    with pytest.raises(UnwritablePathError, match=r"f\.toml: not a regular file \(a FIFO"):
        check_writable(fifo)
    with pytest.raises(WorldError, match=r"f\.toml: file: not a regular file \(a FIFO"):
        load_world(fifo)


def test_write_all_of_writes_every_part_in_order_however_little_each_call_takes(tmp_path, monkeypatch):
    """Calls that take 1-3 bytes (across the parts' boundaries), empty parts, more parts than one writev takes;
    and a call that makes no progress is a full device."""
    parts = [b"", b"head", memoryview(b"abcdefgh")[2:], bytearray(b"x" * 700), b"", b"tail"]
    parts += [b"%d," % k for k in range(600)]
    out = tmp_path / "out.bin"
    fd = os.open(out, os.O_WRONLY | os.O_CREAT)
    calls = [0]
    real_writev = os.writev

    def little(fd_, buffers):
        calls[0] += 1
        assert len(buffers) <= fileio._IOV_MAX
        take = 1 + calls[0] % 3
        return real_writev(fd_, [bytes(b"".join(bytes(b) for b in buffers)[:take])])

    monkeypatch.setattr(os, "writev", little)
    fileio.write_all_of(fd, parts)
    os.close(fd)
    assert out.read_bytes() == b"".join(bytes(p) for p in parts)
    monkeypatch.setattr(os, "writev", lambda fd_, buffers: 0)
    with pytest.raises(OSError) as info:
        fileio.write_all_of(1, [b"abc", b"def"])
    assert info.value.errno == errno.ENOSPC
