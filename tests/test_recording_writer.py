"""Where recordings are written: the writer process and the inline writer give the same file, the episode's
process never imports rerun, and every way the episode's process or the writer can end leaves either a valid
file or no file and one line saying why."""

import os
import pathlib
import pickle
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from ebapf_sim.episode import run_episode
from ebapf_sim.recording import RecordingWriteError, RerunRecorder, read_recording
from ebapf_sim.recording import channel as ch

from .test_recording import rerun_binary, verify

ROOT = pathlib.Path(__file__).resolve().parent.parent


def compare(a, b) -> subprocess.CompletedProcess:
    return subprocess.run([rerun_binary(), "rrd", "compare", str(a), str(b)], capture_output=True, text=True,
                          timeout=60)


def _env(**extra) -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), **extra)


@pytest.mark.parametrize(("world", "controller"), [("paper_wall_gap", "ebapf"), ("u_trap", "ebapf_plus"),
                                                   ("mover_doorway", "ebapf"), ("robots_junction", "ebapf")])
def test_the_writer_process_and_the_inline_writer_write_the_same_recording(tmp_path, monkeypatch, world_of, world,
                                                                           controller):
    w = world_of(world)
    files = {}
    for kind in ("process", "inline"):
        monkeypatch.setenv(ch.WRITER_ENV, kind)
        files[kind] = tmp_path / f"{kind}.rrd"
        rec = RerunRecorder(files[kind], batch_steps=64)
        assert isinstance(rec._channel, ch.ProcessChannel if kind == "process" else ch.InlineChannel)
        run_episode(w, controller, seed=1, max_steps=400, recorder=rec)
    assert verify(files["process"]).returncode == 0
    done = compare(files["process"], files["inline"])
    assert done.returncode == 0, done.stderr[-2000:]


def test_recording_does_not_import_rerun_in_the_episodes_process(tmp_path):
    out = tmp_path / "r.rrd"
    script = textwrap.dedent(f"""
        import sys
        from ebapf_sim import load_world, run_episode
        from ebapf_sim.recording import RerunRecorder
        w = load_world({str(ROOT / 'worlds' / 'paper_collinear.toml')!r})
        run_episode(w, "apf", seed=0, max_steps=300, recorder=RerunRecorder({str(out)!r}))
        print(sorted(m for m in ("rerun", "pyarrow") if m in sys.modules))
    """)
    done = subprocess.run([sys.executable, "-c", script], env=_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
    assert verify(out).returncode == 0 and len(read_recording(out).steps) > 0
    # a fresh writer process keeps an empty string property too (rerun drops one it has no type for yet)
    assert read_recording(out).properties["run"]["entity_root"] == ""


def test_the_writer_process_runs_this_ebapf_sim_whatever_the_current_directory_holds(tmp_path):
    """A directory holding another ebapf_sim (an old checkout) must not stand in for this one in the writer."""
    decoy = tmp_path / "ebapf_sim"
    decoy.mkdir()
    (decoy / "__init__.py").write_text("raise ImportError('the decoy ebapf_sim was imported')\n")
    out = tmp_path / "d.rrd"
    script = textwrap.dedent(f"""
        import sys
        if '' in sys.path:  # (this process must not take the decoy either)
            sys.path.remove('')
        sys.path.insert(0, {str(ROOT)!r})
        from ebapf_sim import load_world, run_episode
        from ebapf_sim.recording import RerunRecorder
        w = load_world({str(ROOT / 'worlds' / 'paper_collinear.toml')!r})
        run_episode(w, "apf", seed=0, max_steps=300, recorder=RerunRecorder({str(out)!r}))
    """)
    done = subprocess.run([sys.executable, "-c", script], env=_env(**{ch.WRITER_ENV: "process"}), cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "decoy" not in done.stderr
    assert verify(out).returncode == 0 and len(read_recording(out).steps) > 0


def _size(path: pathlib.Path) -> int:
    """A file's size (0 while it does not exist)."""
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def _running(pid: int) -> bool:
    """Whether a process runs (an exited orphan may stay a zombie until it is reaped)."""
    try:
        return pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def test_a_killed_episode_process_leaves_a_valid_file_with_the_steps_handed_over(tmp_path):
    """SIGKILL: nothing of the episode's process runs any more; the writer finishes the file on its own."""
    out, flag = tmp_path / "k.rrd", tmp_path / "started"
    script = textwrap.dedent(f"""
        import pathlib
        from ebapf_sim import load_world, run_episode
        from ebapf_sim.recording import RerunRecorder
        w = load_world({str(ROOT / 'worlds' / 'u_trap.toml')!r})
        flag = pathlib.Path({str(flag)!r})
        def tick(step):
            if step == 300:
                from ebapf_sim.recording.channel import channel
                flag.write_text(str(channel().proc.pid))
        run_episode(w, "ebapf", seed=0, max_steps=10**6, params={{"max_equilibria": 0}},
                    recorder=RerunRecorder({str(out)!r}, batch_steps=100), on_step=tick)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], env=_env())
    try:
        deadline = time.time() + 60
        while not flag.exists():
            assert proc.poll() is None and time.time() < deadline, "the episode did not start"
            time.sleep(0.02)
        time.sleep(0.2)
        writer = int(flag.read_text())
        proc.kill()
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.time() + 30  # the writer finishes the file once its input has ended, then exits
    while _running(writer):
        assert time.time() < deadline, "the writer did not finish"
        time.sleep(0.05)
    assert verify(out).returncode == 0
    steps = read_recording(out).steps
    assert len(steps) >= 300 and steps.tolist() == list(range(len(steps)))  # whole batches, in order


def test_ctrl_c_at_the_terminal_reaches_the_episode_not_the_writer(tmp_path):
    """SIGINT to the whole foreground process group (what Ctrl-C does): the command ends as interrupted, 130,
    and the recording it names is valid (the writer, in its own session, finished it)."""
    out = tmp_path / "c.rrd"
    proc = subprocess.Popen([sys.executable, "-m", "ebapf_sim", "run", "u_trap", "--max-steps", "1000000",
                             "--record", str(out)], env=_env(RERUN_ANALYTICS="0"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.time() + 60
        # bytes in the file: the recording has begun (not the empty file the --record check makes and removes
        # before the episode starts; a Ctrl-C then would stop the command before any recording)
        while _size(out) == 0:
            assert proc.poll() is None and time.time() < deadline, "the episode did not start"
            time.sleep(0.02)
        time.sleep(0.5)  # the episode runs (u_trap takes about 5 s)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert " ".join(err.split()) == f"interrupted: the recording {out} keeps the steps so far"  # (wrapped)
    assert verify(out).returncode == 0
    data = read_recording(out)
    assert len(data.steps) > 0 and data.events[-1]["kind"] == "interrupted"


def test_a_writer_that_dies_is_one_error_naming_the_file_and_no_file(tmp_path, world_of, monkeypatch):
    monkeypatch.setenv(ch.WRITER_ENV, "process")
    out = tmp_path / "d.rrd"
    rec = RerunRecorder(out, batch_steps=50)
    writer = rec._channel

    def tick(step):
        if step == 120:
            writer.proc.kill()
            writer.proc.wait()
            time.sleep(0.2)  # the channel's reader sees the end

    with pytest.raises(RecordingWriteError) as info:
        run_episode(world_of("paper_collinear"), "apf", seed=0, max_steps=1000, recorder=rec, on_step=tick)
    message = str(info.value)
    assert message.startswith(f"{out}: cannot write the recording (the recording's writer process ended")
    assert "\n" not in message and not out.exists()
    nxt = RerunRecorder(tmp_path / "next.rrd")  # the next recording starts a new writer
    assert nxt._channel is not writer and nxt._channel.alive
    run_episode(world_of("paper_collinear"), "apf", seed=0, max_steps=60, recorder=nxt)
    assert verify(tmp_path / "next.rrd").returncode == 0


def test_recordings_from_several_threads_share_the_writer_and_match_sequential_ones(tmp_path, world_of):
    w = world_of("paper_collinear")
    seeds = range(4)
    for s in seeds:
        run_episode(w, "ebapf", seed=s, max_steps=200, recorder=RerunRecorder(tmp_path / f"seq{s}.rrd"))
    threads = [threading.Thread(target=run_episode, args=(w, "ebapf"),
                                kwargs={"seed": s, "max_steps": 200,
                                        "recorder": RerunRecorder(tmp_path / f"par{s}.rrd")}) for s in seeds]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    for s in seeds:
        done = compare(tmp_path / f"seq{s}.rrd", tmp_path / f"par{s}.rrd")
        assert done.returncode == 0, done.stderr[-2000:]


def test_frames_survive_any_length_and_split_reads(tmp_path):
    r, w = os.pipe()
    sizes = [0, 1, 7, 65535, 65536, 65537, 3 << 20]
    payloads = [(os.urandom(n), [os.urandom(m) for m in sizes[: k % 4]]) for k, n in enumerate(sizes)]

    def feed():
        for data, buffers in payloads:
            ch.write_frame(w, data, buffers)
        os.close(w)

    t = threading.Thread(target=feed)
    t.start()
    got = []
    while (frame := ch.read_frame(r)) is not None:
        got.append((bytes(frame[0]), [bytes(b) for b in frame[1]]))
    t.join()
    os.close(r)
    assert got == payloads
    for head in (ch._HEADER.pack(100, 0) + b"x" * 10,  # a message cut short is an error, not a shorter message
                 ch._HEADER.pack(0, 2) + (5).to_bytes(8, "little"),  # (its buffers' lengths too)
                 ch._HEADER.pack(1, 1) + (5).to_bytes(8, "little") + b"xab"):  # (and its buffers)
        r, w = os.pipe()
        os.write(w, head)
        os.close(w)
        with pytest.raises(EOFError):
            ch.read_frame(r)
        os.close(r)


def test_messages_arrays_travel_out_of_band_and_arrive_equal():
    """A batch's arrays leave as they are (not copied into the pickle) and the writer gets equal, writable arrays."""
    rows = np.arange(800.0).reshape(200, 4)  # (all of the message fits in the pipe)
    message = ("batch", (1, "", {"odd": np.arange(3, dtype=np.uint8), "rows": rows,
                                "ends": rows[:, :2].astype(np.float32), "every_other": rows[::2],
                                "fortran": np.asfortranarray(rows), "text": "x"}))
    buffers: list = []
    data = pickle.dumps(message, protocol=5, buffer_callback=buffers.append)
    assert len(data) < rows.nbytes  # the contiguous arrays are not in the pickle
    r, w = os.pipe()
    ch.write_frame(w, data, [b.raw() for b in buffers])
    os.close(w)
    frame = ch.read_frame(r)
    os.close(r)
    method, (sid, root, got) = pickle.loads(frame[0], buffers=frame[1])
    assert (method, sid, root, got["text"]) == ("batch", 1, "", "x")
    for key in ("odd", "rows", "ends", "every_other", "fortran"):
        want = message[1][2][key]
        assert got[key].dtype == want.dtype and np.array_equal(got[key], want)
        assert got[key].flags.writeable and got[key].ctypes.data % 8 == 0  # (arrow takes aligned memory only)


def test_a_chunk_filled_batch_by_batch_holds_the_columns_of_its_steps_sent_at_once():
    """The writer works each hand-over's steps out when it comes (StepColumns.add): the chunk it sends holds exactly
    the columns of the same steps added as one batch, final pose included; no steps may follow a final pose."""
    from ebapf_sim.recording.buffer import Steps
    from ebapf_sim.recording.encode import StepColumns, Surfaces

    rng = np.random.default_rng(3)
    rays = 5

    def steps(n, first, prev, final=False):
        rows = rng.normal(size=(n, 16))
        rows[:, 0], rows[:, 1] = np.arange(first, first + n), np.arange(first, first + n) * 0.05
        if final:
            rows[-1, 4:] = np.nan
            rows[-1, 12] = 1.5
        m = n - final
        occ_len = rng.integers(0, 3, n)
        return Steps(rows, rng.normal(size=(m, rays, 2)).astype(np.float32), rng.random((m, rays)) < 0.5,
                     rng.normal(size=(int(occ_len.sum()), 2)), occ_len, final, prev)

    parts = [steps(5, 0, None)]
    parts.append(steps(4, 5, parts[-1].rows[-1, 2:4].copy()))
    parts.append(steps(3, 9, parts[-1].rows[-1, 2:4].copy(), final=True))
    whole = Steps(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("rows", "ends", "hit", "occ", "occ_len")),
                  True, None)
    chunk, once = StepColumns(""), StepColumns("")
    for p in parts:
        chunk.add(p, Surfaces())
    once.add(whole, Surfaces())
    got, want = list(chunk.batches()), list(once.batches())
    assert [g[0] for g in got] == [w[0] for w in want] and len(got) == 14  # every per-step entity, occupancy too
    for (entity, gi, gc), (_, wi, wc) in zip(got, want, strict=True):
        for g, w in zip(gi + gc, wi + wc, strict=True):
            assert g.as_arrow_array().equals(w.as_arrow_array()), entity
    robot = dict((e, c) for e, _, c in got)["/robot"][0].as_arrow_array()
    assert len(robot) == 12 and len(dict((e, c) for e, _, c in got)["/robot/scan"][0].as_arrow_array()) == 11
    with pytest.raises(ValueError, match="final pose"):
        chunk.add(steps(2, 12, None), Surfaces())


def test_a_chunk_sends_its_images_in_runs_of_one_shape():
    from ebapf_sim.recording.encode import FrameValues, Held

    a, b = object(), object()  # two shapes' templates
    held = Held("")
    held.frames = [FrameValues(t, np.array([s]), [0.05 * s], None, None, None, None)
                   for s, t in enumerate((a, a, b, a))]
    assert [[int(f.steps[0]) for f in run] for run in held.frame_runs()] == [[0, 1], [2], [3]]
