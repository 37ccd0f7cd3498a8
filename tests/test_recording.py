"""Rerun recordings: what is in the file, where it lands, and that every exit leaves a valid file."""

import dataclasses
import json
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from rerun.chunk import RrdReader

from ebapf_sim.episode import run_episode
from ebapf_sim.recording import (
    ENTITY_PATHS,
    RecordingPathError,
    RerunRecorder,
    SharedRecording,
    check_record_path,
    default_record_path,
    read_component,
    read_recording,
)

ROOT = pathlib.Path(__file__).resolve().parent.parent
ICD = pathlib.Path("/usr/share/vulkan/icd.d/lvp_icd.x86_64.json")
# the screenshot tool lives beside the checkout, in shared/tools (EBAPF_RRD_SHOT overrides)
SHOT = pathlib.Path(os.environ.get("EBAPF_RRD_SHOT", ROOT.parent / "shared" / "tools" / "rrd_shot.py"))
PER_STEP = ("robot", "path", "scan", "hits", "f_att", "f_rep", "f_src", "f_total", "distance_to_goal", "speed",
            "force", "clearance", "surface_robot")


def static_columns(reader) -> dict[str, dict[str, list]]:
    """Entity -> component -> value (as a python list) of every static chunk, merged per entity."""
    out: dict[str, dict[str, list]] = {}
    for chunk in reader.stream().filter(is_static=True):
        rb = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        cols.update({name: rb.column(name).to_pylist()[-1] for name in rb.schema.names})
    return out


def rerun_binary() -> str:
    import rerun_cli

    return str(pathlib.Path(rerun_cli.__file__).parent / "rerun")


def verify(path) -> subprocess.CompletedProcess:
    return subprocess.run([rerun_binary(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)


def without_wall(d):
    return {k: v for k, v in d.items() if k != "wall_time_s"}


class CapturingRecorder(RerunRecorder):
    """Also keeps the field images it was given, to check what landed in the file."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.fields = {}

    def log_step(self, rec):
        if rec.field is not None:
            self.fields[rec.step] = rec.field
        self.grid = rec.grid  # the episode's grid object: its final state once the episode is over
        super().log_step(rec)


@pytest.fixture(scope="module")
def wall_gap(tmp_path_factory, request):
    """paper_wall_gap, EB-APF seed 0, recorded with a small batch (several send_columns batches)."""
    from ebapf_sim.world import load_world

    world = load_world(ROOT / "worlds" / "paper_wall_gap.toml")
    path = tmp_path_factory.mktemp("rec") / "wall_gap.rrd"
    rec = CapturingRecorder(path, batch_steps=97)
    result = run_episode(world, "ebapf", seed=0, recorder=rec, compute_optimal=False)
    return world, result, path, rec


COMPONENT = {"robot": "Points2D:positions", "path": "LineStrips2D:strips", "scan": "LineStrips2D:strips",
             "hits": "Points2D:positions", "surface_robot": "Points3D:positions",
             **{k: "Arrows2D:vectors" for k in ("f_att", "f_rep", "f_src", "f_total")},
             **{k: "Scalars:scalars" for k in ("distance_to_goal", "speed", "force", "clearance")}}


# -- contents -------------------------------------------------------------------------------------
def test_per_step_entities_have_one_row_per_step(wall_gap):
    _, result, path, _ = wall_gap
    n = result.steps
    assert result.outcome == "reached_goal"
    for key in PER_STEP:
        steps, _, _ = read_component(path, "/" + ENTITY_PATHS[key], COMPONENT[key])
        # the pose, path and distance also get a row for the final pose (the goal), the rest stop at n-1
        expected = np.arange(n + 1) if key in ("robot", "path", "distance_to_goal", "surface_robot") else np.arange(n)
        np.testing.assert_array_equal(steps, expected, err_msg=key)


def test_static_world_is_recorded(wall_gap):
    world, _, path, _ = wall_gap
    reader = RrdReader(str(path))
    static = static_columns(reader)
    strips = static["/world/obstacles"]["LineStrips2D:strips"]
    assert len(strips) == len(world.obstacles)
    for strip, obstacle in zip(strips, world.obstacles, strict=True):
        assert strip[0] == strip[-1]  # closed
        np.testing.assert_allclose(strip[:-1], obstacle.vertices, atol=1e-5)
    goal = static["/world/goal"]
    np.testing.assert_allclose(goal["Ellipses2D:half_sizes"][0], [world.goal.tolerance_m] * 2)
    for top in ("/world", "/map", "/field", "/robot", "/sources"):  # shown y-up in the 2D view
        assert static[top]["Transform3D:scale"] == [[1.0, -1.0, 1.0]]


def test_trajectory_round_trips_exactly_at_float32(tmp_path, world_of):
    world = world_of("paper_collinear")
    path = tmp_path / "c.rrd"
    result = run_episode(world, "ebapf", seed=1, recorder=RerunRecorder(path, batch_steps=7), compute_optimal=False)
    data = read_recording(path)
    assert result.outcome == "reached_goal"
    np.testing.assert_array_equal(data.steps, np.arange(result.steps + 1))
    assert np.array_equal(data.positions, result.trajectory.astype(np.float32))
    np.testing.assert_allclose(data.sim_time, data.steps * 0.05, atol=1e-9)
    goal = np.array(world.goal.position)
    np.testing.assert_allclose(data.metrics["distance_to_goal"], np.hypot(*(result.trajectory - goal).T), atol=1e-12)
    assert np.isnan(data.metrics["speed"][-1]) and not np.isnan(data.metrics["speed"][:-1]).any()


def test_recorded_and_unrecorded_outcomes_are_identical(wall_gap):
    world, recorded, _, _ = wall_gap
    plain = run_episode(world, "ebapf", seed=0, compute_optimal=False)
    assert without_wall(recorded.as_dict()) == without_wall(plain.as_dict())
    assert np.array_equal(recorded.trajectory, plain.trajectory)


def test_events_and_properties_are_recorded(wall_gap):
    world, result, path, _ = wall_gap
    data = read_recording(path)
    assert [(e["step"], e["kind"]) for e in data.events] == [(e.step, e.kind) for e in result.events]
    assert data.events[-1]["kind"] == "goal_reached" and data.events[-1]["step"] == result.steps
    levels = {e["kind"]: e["level"] for e in data.events}
    assert levels["equilibrium"] == "WARN" and levels["source_injected"] == "INFO"
    run = data.properties["run"]
    assert (run["world"], run["controller"], run["seed"]) == (world.name, "ebapf", 0)
    import ebapf_sim

    assert run["version"] == ebapf_sim.__version__
    assert data.properties["params"]["source_offset_m"] == 1.0
    assert data.properties["result"]["steps"] == result.steps
    assert data.properties["result"]["outcome"] == "reached_goal"


def test_field_image_cells_land_at_their_world_coordinates(wall_gap):
    world, _, path, rec = wall_gap
    reader = RrdReader(str(path))
    static = static_columns(reader)["/field/potential"]
    [[tx, ty, _]] = static["Transform3D:translation"]
    [[sx, sy, _]] = static["Transform3D:scale"]
    steps, _, buffers = read_component(reader, "/field/potential", "DepthImage:buffer")
    _, _, formats = read_component(reader, "/field/potential", "DepthImage:format")
    assert list(steps) == sorted(rec.fields)
    step = int(steps[-1])
    f = rec.fields[step]
    [fmt] = formats[-1]
    h, w = f.u.shape
    assert (fmt["height"], fmt["width"]) == (h, w)
    img = np.asarray(buffers[-1], np.uint8).reshape(h, w)
    u_max = read_recording(path).properties["field"]["u_max_j"]
    f0, (x, y) = rec.fields[0], world.robot.start  # the colour range tops 1.1 x the start's potential
    assert u_max == pytest.approx(1.1 * f0.u[int((y - f0.y0) / f0.cell_m), int((x - f0.x0) / f0.cell_m)])
    assert 25.0 < u_max < 40.0  # the paper worlds' scale
    expected = np.rint(np.clip(f.u, 0, u_max) * (255 / u_max)).astype(np.uint8)
    np.testing.assert_array_equal(img, expected)
    # pixel (row iy, col ix) spans [tx + ix*sx, tx + (ix+1)*sx] x [ty + iy*sy, ...]: its centre is the cell's
    for iy, ix in [(0, 0), (h - 1, w - 1), (37, 151), (h // 2, 3)]:
        assert tx + (ix + 0.5) * sx == pytest.approx(f.x0 + (ix + 0.5) * f.cell_m)
        assert ty + (iy + 0.5) * sy == pytest.approx(f.y0 + (iy + 0.5) * f.cell_m)


def test_occupancy_rows_add_up_to_the_known_map(wall_gap):
    """Each row holds the cells that became known at its step; all of them together are the final map."""
    _, result, path, rec = wall_gap
    reader = RrdReader(str(path))
    steps, _, rows = read_component(reader, "/map/occupancy", "Points2D:positions")
    assert steps[0] == 0 and list(steps) == sorted(set(steps.tolist())) and steps[-1] <= result.steps
    cells = np.concatenate([np.asarray(r, float).reshape(-1, 2) for r in rows])
    np.testing.assert_allclose(cells, rec.grid.occupied_centers, atol=1e-5)  # float32 in the file
    assert all(len(r) > 0 for r in rows)


def test_sources_appear_on_injection_and_are_cleared_when_they_vanish(wall_gap):
    _, result, path, _ = wall_gap
    reader = RrdReader(str(path))
    steps, _, rows = read_component(reader, "/sources", "Points2D:positions")
    shown = dict(zip(steps.tolist(), rows, strict=True))
    injected = [e for e in result.events if e.kind == "source_injected"]
    assert injected
    for e in injected:
        assert np.allclose(shown[e.step].reshape(-1, 2)[-1], e.position, atol=1e-5)
    clear_steps, _, _ = read_component(reader, "/sources", "Clear:is_recursive")
    vanished_alone = sorted({e.step for e in result.events if e.kind == "source_vanished"}
                            - {e.step for e in injected})
    assert vanished_alone and clear_steps.tolist() == vanished_alone


def test_wants_field_policy(tmp_path):
    rec = RerunRecorder(tmp_path / "x.rrd", field_every=20)
    assert rec.wants_field(0, False, False)
    rec._last_field_step, rec._grid_dirty = 0, False
    assert not rec.wants_field(5, False, False)
    assert not rec.wants_field(6, True, False)  # changed, but too soon
    assert rec.wants_field(7, False, True)  # sources changed: always
    assert rec.wants_field(20, False, False)  # the change at 6 is still pending
    rec._last_field_step, rec._grid_dirty = 20, False
    assert not rec.wants_field(45, False, False)  # nothing changed


# -- files and exits ------------------------------------------------------------------------------
def test_file_is_valid_and_has_a_blueprint(wall_gap):
    _, _, path, _ = wall_gap
    assert verify(path).returncode == 0
    reader = RrdReader(str(path))
    assert reader.blueprints()
    rec = reader.recordings()
    assert len(rec) == 1 and rec[0].recording_id == "paper-wall-gap_ebapf_seed0"


def test_same_episode_gives_the_same_recording(tmp_path, world_of):
    world = world_of("paper_collinear")
    paths = [tmp_path / "a.rrd", tmp_path / "b.rrd"]
    for path in paths:
        run_episode(world, "ebapf", seed=2, max_steps=300, recorder=RerunRecorder(path, batch_steps=64),
                    compute_optimal=False)
    proc = subprocess.run([rerun_binary(), "rrd", "compare", *map(str, paths)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stdout[-2000:]


def test_entity_root_is_validated(tmp_path):
    for bad in ("a b", ".", "../x", "a/./b", None):
        with pytest.raises(ValueError, match="entity_root"):
            RerunRecorder(tmp_path / "x.rrd", entity_root=bad)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="field_every: must be an integer >= 1"):
            RerunRecorder(tmp_path / "x.rrd", field_every=bad)
    assert RerunRecorder(tmp_path / "x.rrd", entity_root="/runs/apf/").root == "runs/apf"


def test_interrupted_run_leaves_a_valid_readable_file(tmp_path, world_of):
    path = tmp_path / "int.rrd"

    def stop(step):
        if step == 50:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_episode(world_of("paper_wall_gap"), "ebapf", seed=0, recorder=RerunRecorder(path), on_step=stop)
    assert verify(path).returncode == 0, verify(path).stderr
    data = read_recording(path)
    np.testing.assert_array_equal(data.steps, np.arange(50))
    assert data.events[-1]["kind"] == "interrupted"
    assert data.properties["result"]["outcome"] == "interrupted"


@pytest.mark.slow
def test_sigterm_leaves_a_valid_file(tmp_path):
    path = tmp_path / "term.rrd"
    script = textwrap.dedent(f"""
        import pathlib, sys
        from ebapf_sim.episode import run_episode
        from ebapf_sim.recording import RerunRecorder
        from ebapf_sim.signals import sigterm_as_interrupt
        from ebapf_sim.world import load_world
        w = load_world({str(ROOT / 'worlds' / 'u_trap.toml')!r})  # ebapf never leaves it
        flag = pathlib.Path({str(tmp_path / 'started')!r})
        def tick(step):
            if step == 20:
                flag.touch()
        with sigterm_as_interrupt():
            try:
                run_episode(w, "ebapf", seed=0, max_steps=10**6, params={{"max_equilibria": 0}},
                            recorder=RerunRecorder({str(path)!r}), on_step=tick)
            except KeyboardInterrupt:
                sys.exit(130)
    """)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-c", script], env=env)
    try:
        deadline = time.time() + 60
        while not (tmp_path / "started").exists():
            assert proc.poll() is None and time.time() < deadline, "the episode did not start"
            time.sleep(0.05)
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert verify(path).returncode == 0
    assert len(read_recording(path).steps) >= 20


def test_close_is_idempotent_and_context_manager_closes(tmp_path, world_of):
    path = tmp_path / "cm.rrd"
    with RerunRecorder(path) as rec:
        run_episode(world_of("paper_collinear"), "apf", seed=0, max_steps=30, recorder=rec, compute_optimal=False)
    rec.close()
    assert verify(path).returncode == 0
    with RerunRecorder(tmp_path / "never.rrd"):
        pass  # never begun: nothing is written, nothing fails


def test_shared_recording_holds_each_run_under_its_root(tmp_path, world_of):
    world = world_of("paper_collinear")
    path = tmp_path / "cmp.rrd"
    results = {}
    with SharedRecording(path, "cmp-seed0") as shared:
        for name in ("apf", "ebapf"):
            results[name] = run_episode(world, name, seed=0, max_steps=120, recorder=shared.recorder(name),
                                        compute_optimal=False)
    assert verify(path).returncode == 0
    reader = RrdReader(str(path))
    assert [r.recording_id for r in reader.recordings()] == ["cmp-seed0"] and reader.blueprints()
    for name, result in results.items():
        data = read_recording(path, name)
        n = len(data.steps)
        assert n >= result.steps and np.array_equal(data.positions, result.trajectory[:n].astype(np.float32))
        assert data.properties["run"]["controller"] == name
    with pytest.raises(ValueError):
        SharedRecording(tmp_path / "x.rrd", "x").recorder("")


def test_check_record_path(tmp_path):
    assert check_record_path(tmp_path / "ok.rrd") == tmp_path / "ok.rrd"
    cases = {tmp_path: "is a directory", tmp_path / "missing" / "x.rrd": "does not exist",
             tmp_path / "x.txt": "must end in .rrd"}
    (tmp_path / "file").write_text("")
    cases[tmp_path / "file" / "x.rrd"] = "not a directory"
    for bad, why in cases.items():
        with pytest.raises(RecordingPathError, match=why) as info:
            check_record_path(bad)
        msg = str(info.value)
        assert "\n" not in msg and str(bad) in msg
    assert isinstance(RecordingPathError("x"), ValueError)
    assert default_record_path("paper-wall-gap", "ebapf", 3) == pathlib.Path("paper-wall-gap_ebapf_seed3.rrd")
    with pytest.raises(RecordingPathError):
        RerunRecorder(tmp_path / "missing" / "x.rrd")


def test_check_record_path_unwritable_directory(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    if os.geteuid() == 0:  # root may write anywhere: make the permission check answer as for a user
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode: False if pathlib.Path(p) == ro else real(p, mode))
    try:
        with pytest.raises(RecordingPathError, match="not writable"):
            check_record_path(ro / "x.rrd")
    finally:
        ro.chmod(0o700)


def test_log_step_before_begin_is_an_error(tmp_path):
    with pytest.raises(RuntimeError):
        RerunRecorder(tmp_path / "x.rrd").log_step(None)


# -- the viewer -----------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.viewer
@pytest.mark.skipif(not ICD.exists(), reason="needs Mesa's lavapipe Vulkan driver (mesa-vulkan-drivers)")
@pytest.mark.skipif(not SHOT.exists(), reason=f"needs the screenshot tool {SHOT} (set EBAPF_RRD_SHOT to its path)")
def test_viewer_shows_the_world(wall_gap, tmp_path):
    image = pytest.importorskip("PIL.Image")
    _, result, path, _ = wall_gap
    out = tmp_path / "world.png"
    proc = subprocess.run([sys.executable, str(SHOT), str(path), str(out), "--step", str(result.steps // 2),
                           "--view", "World", "--port", "19871", "--min-age", "2"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    pixels = np.asarray(image.open(out).convert("RGB")).reshape(-1, 3)
    colours = np.unique(pixels, axis=0)
    background = np.bincount(np.ravel_multi_index(pixels.T, (256, 256, 256))).argmax()
    assert len(colours) > 200  # the colour-mapped field, obstacles, robot, path
    assert (np.ravel_multi_index(pixels.T, (256, 256, 256)) != background).mean() > 0.3


def test_events_read_back_as_plain_values(wall_gap):
    _, result, path, _ = wall_gap
    data = read_recording(path)
    assert json.loads(json.dumps(data.events)) == data.events  # plain JSON values, nothing lost
    for got, e in zip(data.events, result.events, strict=True):
        assert set(got) == {"step", "sim_time", "kind", "level", "text"}
        assert (got["step"], got["kind"]) == (e.step, e.kind)
        assert got["sim_time"] == pytest.approx(e.step * 0.05, abs=1e-9)
        x, y = e.position
        assert got["text"] == f"{e.kind} at ({x:.2f}, {y:.2f})" + (f": {e.detail}" if e.detail else "")
    with pytest.raises(dataclasses.FrozenInstanceError):
        data.steps = None


def test_world_file_is_stored_and_reads_back_to_the_same_world(wall_gap, tmp_path):
    from ebapf_sim.world import load_world

    world, _, path, _ = wall_gap
    toml = read_recording(path).properties["run"]["world_toml"]
    (tmp_path / "back.toml").write_text(toml)
    back = load_world(tmp_path / "back.toml")
    assert dataclasses.replace(back, source=world.source) == world


def test_controller_state_is_recorded(tmp_path, world_of):
    """ebapf_plus's planned path (its ``Viz`` points) appears under /controller/path, from the robot on."""
    from ebapf_sim.episode import run_episode
    from ebapf_sim.recording import RerunRecorder, read_component

    path = tmp_path / "plus.rrd"
    world = world_of("u_trap")
    r = run_episode(world, "ebapf_plus", seed=0, recorder=RerunRecorder(path), compute_optimal=False)
    assert r.reached_goal
    steps, _, rows = read_component(path, "/controller/path", "Points2D:positions")
    assert steps[0] == 0 and len(steps) > 1  # logged at the first step, again when the plan changes
    first = np.asarray(rows[0]).reshape(-1, 2)
    assert first.shape[0] > 2 and np.linalg.norm(first[0] - np.array(world.robot.start)) < world.robot.radius_m


def _drawing_controller(script):
    """An ``apf`` controller whose trace carries ``script(step)`` (a Viz or None) as its drawings."""
    from ebapf_sim.controllers.registry import controller_class

    class Drawing(controller_class("apf")):
        name = "drawing"

        def act(self, obs):
            cmd, trace = super().act(obs)
            return cmd, dataclasses.replace(trace, viz=script(obs.step))

    return Drawing()


@pytest.mark.parametrize("root", ["", "cmp"])
def test_controller_drawings_are_logged_when_they_change_and_cleared_when_empty(tmp_path, world_of, root):
    from ebapf_sim.types import Viz

    first = Viz(circles=(("ring", ((1.0, 2.0, 0.5),)),), points=(("marks", ((3.0, 4.0), (5.0, 6.0))),),
                text=(("label", "first"),))
    second = Viz(circles=(("ring", ((1.5, 2.5, 0.25), (7.0, 8.0, 1.0))),), points=(("marks", ()),),
                 text=(("label", "second"),))
    gone = Viz(circles=(("ring", ()),), points=(("marks", ()),), text=(("label", "second"),))

    def script(step):
        return None if step == 4 else first if step < 6 else second if step < 9 else gone

    path = tmp_path / "viz.rrd"
    if root:
        with SharedRecording(path, "viz") as shared:
            run_episode(world_of("paper_collinear"), _drawing_controller(script), max_steps=12,
                        recorder=shared.recorder(root))
    else:
        run_episode(world_of("paper_collinear"), _drawing_controller(script), max_steps=12,
                    recorder=RerunRecorder(path))
    base = f"/{root}/controller" if root else "/controller"
    reader = RrdReader(str(path))
    steps, _, centres = read_component(reader, f"{base}/ring", "Ellipses2D:centers")
    _, _, halves = read_component(reader, f"{base}/ring", "Ellipses2D:half_sizes")
    assert steps.tolist() == [0, 6]  # step 4 (no drawings) and repeats change nothing
    np.testing.assert_array_equal(centres[0].reshape(-1, 2), [[1.0, 2.0]])
    np.testing.assert_array_equal(halves[0].reshape(-1, 2), [[0.5, 0.5]])
    np.testing.assert_array_equal(centres[1].reshape(-1, 2), [[1.5, 2.5], [7.0, 8.0]])
    np.testing.assert_array_equal(halves[1].reshape(-1, 2), [[0.25, 0.25], [1.0, 1.0]])
    assert read_component(reader, f"{base}/ring", "Clear:is_recursive")[0].tolist() == [9]
    steps, _, points = read_component(reader, f"{base}/marks", "Points2D:positions")
    assert steps.tolist() == [0]
    np.testing.assert_array_equal(points[0].reshape(-1, 2), [[3.0, 4.0], [5.0, 6.0]])
    assert read_component(reader, f"{base}/marks", "Points2D:labels")[2] == [["marks"]]
    assert read_component(reader, f"{base}/marks", "Clear:is_recursive")[0].tolist() == [6]
    steps, _, texts = read_component(reader, f"{base}/label", "TextDocument:text")
    assert steps.tolist() == [0, 6] and texts == [["first"], ["second"]]
    static = static_columns(reader)
    assert static[base]["Transform3D:scale"] == [[1.0, -1.0, 1.0]]  # drawn y-up like the world


class FinalEventsOnly(RerunRecorder):
    """Passes ``end`` only the final events (goal reached, timeout), as the episode loop is meant to."""

    def end(self, result, final_events=()):
        super().end(result, [e for e in final_events if e.kind in ("goal_reached", "timeout")])


@pytest.mark.parametrize("max_steps", [None, 40])  # reaches the goal; times out
def test_end_with_only_the_final_events_gives_the_same_file(tmp_path, world_of, max_steps):
    world = world_of("paper_collinear")
    results, data = [], []
    for cls in (RerunRecorder, FinalEventsOnly):
        path = tmp_path / f"{cls.__name__}.rrd"
        results.append(run_episode(world, "ebapf", seed=1, max_steps=max_steps, recorder=cls(path)))
        data.append(read_recording(path))
    result = results[0]
    assert result.outcome == ("timeout" if max_steps else "reached_goal")
    for d in data:
        assert [(e["step"], e["kind"]) for e in d.events] == [(e.step, e.kind) for e in result.events]
        assert d.events[-1]["kind"] == result.outcome.replace("reached_goal", "goal_reached")
        assert d.events[-1]["step"] == result.steps
        np.testing.assert_array_equal(d.steps, np.arange(result.steps + 1))  # the final pose too
        assert np.array_equal(d.positions, result.trajectory.astype(np.float32))
    assert data[0].events == data[1].events and data[0].properties == data[1].properties
    proc = subprocess.run([rerun_binary(), "rrd", "compare", "--unordered",
                           *(str(tmp_path / f"{c}.rrd") for c in ("RerunRecorder", "FinalEventsOnly"))],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout[-2000:]


def test_steps_driven_by_an_outside_force_are_recorded(tmp_path):
    """Episode.step(force): every step is in the file, the force is the total, the field components are zero."""
    from ebapf_sim import Episode
    from ebapf_sim.world import load_world

    path = tmp_path / "outside.rrd"
    ep = Episode(load_world(ROOT / "worlds" / "paper_collinear.toml"), "ebapf", recorder=RerunRecorder(path))
    ep.reset()
    for _ in range(40):
        ep.step(np.array([0.6, 0.2]))
    ep.close()
    data = read_recording(path)
    assert list(data.steps) == list(range(40))
    np.testing.assert_allclose(data.positions, ep.result().trajectory[:40], atol=1e-5)
    _, _, totals = read_component(path, "/robot/forces/total", "Arrows2D:vectors")
    _, _, attractive = read_component(path, "/robot/forces/attractive", "Arrows2D:vectors")
    direction = np.array([0.6, 0.2]) / np.hypot(0.6, 0.2)  # arrows are scaled for display: compare directions
    assert len(totals) == 40
    assert all(np.allclose((v := np.asarray(t, float).reshape(-1)[:2]) / np.hypot(*v), direction, atol=1e-5)
               for t in totals)
    assert all(np.allclose(np.asarray(a), 0.0) for a in attractive)
    assert data.properties["result"]["outcome"] == "interrupted"


def test_rays_and_hits_are_each_step_s_scan(tmp_path, world_of):
    """/robot/scan holds every step's beams (robot -> end point) and /robot/scan/hits the ends that hit, in beam
    order: what the step's observation held then (the buffer copies it at once)."""
    seen = {}

    class Keep(RerunRecorder):
        def log_step(self, rec):
            seen[rec.step] = (rec.position.copy(), rec.scan.points.copy(), rec.scan.hit.copy())
            super().log_step(rec)

    path = tmp_path / "rays.rrd"
    run_episode(world_of("paper_collinear"), "ebapf", seed=0, max_steps=150, recorder=Keep(path, batch_steps=64))
    steps, _, strips = read_component(path, "/robot/scan", "LineStrips2D:strips")
    hit_steps, _, hits = read_component(path, "/robot/scan/hits", "Points2D:positions")
    assert steps.tolist() == hit_steps.tolist() == sorted(seen)
    for step, rays, ends in zip(steps.tolist(), strips, hits, strict=True):
        pos, points, hit = seen[step]
        want = np.stack([np.broadcast_to(pos, points.shape), points], axis=1).astype(np.float32)
        np.testing.assert_array_equal(np.asarray(rays, np.float32), want)
        np.testing.assert_array_equal(np.asarray(ends, np.float32).reshape(-1, 2), points[hit].astype(np.float32))


@pytest.mark.parametrize("batch_steps", [37, 250])
def test_the_robot_on_the_surface_stands_on_the_latest_image_under_it(tmp_path, world_of, batch_steps):
    """/field/surface/robot's height at each step is the surface of the latest field image logged at or before
    that step, under the robot, however the steps were batched (images and steps come in different hand-overs:
    an image's row is its batch's)."""
    from bisect import bisect_right

    from ebapf_sim.recording.style import FieldGeometry

    seen = {}

    class Keep(CapturingRecorder):
        def log_step(self, rec):
            seen[rec.step] = rec.position.copy()
            super().log_step(rec)

    path = tmp_path / "surface.rrd"
    rec = Keep(path, batch_steps=batch_steps)
    result = run_episode(world_of("paper_wall_gap"), "ebapf", seed=0, max_steps=3000, recorder=rec)
    seen[result.steps] = result.trajectory[-1]  # the final pose
    steps, _, points = read_component(path, "/field/surface/robot", "Points3D:positions")
    assert len(steps) > 1100 and len(rec.fields) > 10  # (two chunks; images from grid changes and sources)
    u_max = read_recording(path).properties["field"]["u_max_j"]
    image_steps = sorted(rec.fields)
    for step, p in zip(steps.tolist(), points, strict=True):
        f = rec.fields[image_steps[bisect_right(image_steps, step) - 1]]
        g = FieldGeometry(f.u.shape, f.x0, f.y0, f.cell_m, u_max)
        q = np.rint(np.clip(f.u, 0.0, u_max) * (255.0 / u_max)).astype(np.uint8)
        want = np.float32(g.heights_at(q, seen[step][None, :])[0])
        assert np.asarray(p).reshape(-1)[2] == want, step


def test_two_recordings_of_one_process_never_write_one_file(tmp_path, world_of):
    """The second is refused when it opens, and the first's file stays whole (both had made a corrupt file)."""
    from ebapf_sim import Episode
    from ebapf_sim.recording import RecordingPathError

    path = tmp_path / "same.rrd"
    first = Episode(world_of("paper_collinear"), "apf", seed=0, max_steps=40, recorder=RerunRecorder(path))
    first.reset()
    second = Episode(world_of("paper_collinear"), "apf", seed=1, max_steps=40, recorder=RerunRecorder(path))
    with pytest.raises(RecordingPathError, match="another recording of this process is writing this file"):
        second.reset()
    with pytest.raises(RecordingPathError, match="another recording"):
        SharedRecording(path, "s")
    while not (out := first.step()).terminated and not out.truncated:
        pass
    first.close()
    assert verify(path).returncode == 0 and len(read_recording(path).steps) == 41
    run_episode(world_of("paper_collinear"), "apf", seed=1, max_steps=40, recorder=RerunRecorder(path))  # free again
    assert verify(path).returncode == 0


def test_a_closed_shared_recording_hands_out_no_recorder(tmp_path):
    shared = SharedRecording(tmp_path / "s.rrd", "s")
    shared.close()
    with pytest.raises(RuntimeError, match="this shared recording is closed"):
        shared.recorder("apf")


def test_read_recording_says_what_it_cannot_read_naming_the_file(tmp_path, world_of):
    from ebapf_sim.recording import RecordingReadError

    good = tmp_path / "fleet.rrd"
    run_episode(world_of("robots_swap"), "ebapf", seed=0, max_steps=30, recorder=RerunRecorder(good))
    (tmp_path / "text.rrd").write_text("not a recording\n")
    (tmp_path / "cut.rrd").write_bytes(good.read_bytes()[:16])
    unreadable = "cannot read it as a recording"
    cases = {tmp_path / "none.rrd": "no such file", tmp_path: "not a file", tmp_path / "text.rrd": unreadable,
             tmp_path / "cut.rrd": unreadable}
    for path, why in cases.items():
        with pytest.raises(RecordingReadError, match=why) as info:
            read_recording(path)
        assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)
    with pytest.raises(RecordingReadError, match=r"no episode under the entity root 'apf'; its roots: 'robots/0', "
                                                 r"'robots/1'"):
        read_recording(good, "apf")
    assert len(read_recording(good, "robots/1").steps) == 31


def test_a_root_does_not_read_the_properties_of_a_root_that_extends_it_with_a_dot(tmp_path, world_of):
    path = tmp_path / "s.rrd"
    with SharedRecording(path, "s") as shared:
        for root in ("a", "a.b"):
            run_episode(world_of("paper_collinear"), "apf", seed=0, max_steps=20, recorder=shared.recorder(root))
    assert sorted(read_recording(path, "a").properties) == sorted(read_recording(path, "a.b").properties)
    assert not any("." in name for name in read_recording(path, "a").properties)
