"""gsvloc.batch.localize_batch and `gsvloc batch`: many drives on worker processes and on Ray, the same outputs as
`gsvloc run`, failures recorded, killed workers retried, interrupted batches resumed, Ray optional."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import gsvloc
from gsvloc import batch, cli
from gsvloc.batch import FAULT_ENV, collect_drives, compare_runs, complete_run, localize_batch
from gsvloc.outputs import OUTPUT_FILES
from gsvloc.sim.simulate import SimulationOptions, simulate
from gsvloc.sim.trajectory import RouteOptions
from gsvloc.sim.world import PROCEDURAL
from gsvloc.store import PanoramaStore

pytestmark = [pytest.mark.integration, pytest.mark.cli]

ROOT = Path(__file__).resolve().parents[1]
# Three tiny drives (84 m, 2 Hz frames of 160x120, 512 px panoramas), each about its own origin 1 km apart, so that
# one store holds all their panoramas without overlap; few frames each, so that a drive takes a few seconds.
DRIVES = [SimulationOptions(seed=20 + k, origin_lat_deg=25.0478 + 0.01 * k, pano_width=512, frame_width=160,
                            frame_height=120, frame_rate_hz=2.0, route=RouteOptions(length_m=84.0, num_stops=0))
          for k in range(3)]
MAX_FRAMES, EVERY = 16, 4
OPTIONS = {"max_frames": MAX_FRAMES, "streetview_every": EVERY}
RUN_FLAGS = ["--max-frames", str(MAX_FRAMES), "--every", str(EVERY)]


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """The three drives' folders and a store of all their panoramas."""
    root = tmp_path_factory.mktemp("batch_drives")
    paths = []
    for k, options in enumerate(DRIVES):
        paths.append(root / f"drive{k}")
        simulate(paths[-1], options, progress=False, photo_dir=PROCEDURAL)
    store = root / "panoramas.sqlite"
    with PanoramaStore(store) as s:
        for path in paths:
            s.import_dataset(gsvloc.Dataset.open(path))
    return paths, store


@pytest.fixture(scope="module")
def sequential(drives, tmp_path_factory):
    """The sequential path: `gsvloc run` on each drive, one after the other."""
    paths, store = drives
    out = tmp_path_factory.mktemp("batch_sequential")
    for path in paths:
        assert cli.main(["run", str(path), "--out", str(out / path.name), "--store", str(store), "-q"]
                        + RUN_FLAGS) == 0
    return out


def same_outputs(run: Path, reference: Path) -> None:
    """A batch's run folder holds what `gsvloc run` wrote: frames.csv and updates.csv byte for byte, and the same
    files, statuses and counts."""
    for name in ("frames.csv", "updates.csv"):
        assert (run / name).read_bytes() == (reference / name).read_bytes(), compare_runs(run, reference, rtol=0)
    summary, expected = (json.loads((f / "summary.json").read_text()) for f in (run, reference))
    assert summary["updates"] == expected["updates"] and summary["frames_processed"] == expected["frames_processed"]
    for source, entry in expected["sources"].items():
        got = summary["sources"][source]
        assert got["rows"] == entry["rows"] and got["statuses"] == entry["statuses"], source
        if entry.get("error", {}).get("rmse_m") is not None:
            assert got["error"]["rmse_m"] == entry["error"]["rmse_m"], source
    assert sorted(p.name for p in run.iterdir()) == sorted(p.name for p in reference.iterdir())
    assert set(summary["files"].values()) <= set(OUTPUT_FILES)


def no_partial_folders(out: Path) -> None:
    assert not [p.name for p in out.iterdir() if p.name.startswith(batch.PARTIAL_PREFIX)]


def check_batch_files(out: Path, report) -> dict:
    written = json.loads((out / "batch.json").read_text())
    assert written == json.loads(json.dumps(gsvloc.io.json_value(report.to_dict())))
    with open(out / "batch.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["drive"] for r in rows] == [d.name for d in report.drives]
    assert [r["status"] for r in rows] == [d.status for d in report.drives]
    assert (out / "batch.md").read_text().count("\n") == len(report.drives) + 2
    return written


def test_processes_write_what_gsvloc_run_writes(drives, sequential, tmp_path):
    paths, store = drives
    out = tmp_path / "batch"
    report = localize_batch(paths, store, out, workers=2, options=OPTIONS)
    assert report.ok and [d.status for d in report.drives] == ["ok"] * 3 and report.workers == 2
    for path, outcome in zip(paths, report.drives):
        assert outcome.name == path.name and outcome.attempts == 1
        same_outputs(out / path.name, sequential / path.name)
        summary = json.loads((out / path.name / "summary.json").read_text())
        assert outcome.metrics == batch.drive_metrics(summary)
        assert outcome.metrics["frames"] == MAX_FRAMES
        assert outcome.metrics["fused_rmse_m"] == summary["sources"]["fused"]["error"]["rmse_m"]
        assert outcome.timings["wall_s"] > 0 and outcome.timings["worker"]
    # Every drive has rows of every kind and some fused estimates: the comparison above is not of empty files.
    assert sum(d.metrics["sources"]["fused"]["ok"] for d in report.drives) > 0
    assert sum(d.metrics["sources"]["streetview"]["ok"] for d in report.drives) > 0
    written = check_batch_files(out, report)
    assert written["counts"] == {"ok": 3, "failed": 0, "skipped": 0}
    assert written["throughput"]["frames"] == 3 * MAX_FRAMES and written["throughput"]["frames_per_s"] > 0
    assert len({d["timings"]["worker"] for d in written["drives"]}) <= 2
    no_partial_folders(out)


def test_ray_writes_what_gsvloc_run_writes(drives, sequential, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install gsvloc[ray]; scripts/dev.sh does)")
    paths, store = drives
    out = tmp_path / "batch"
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        report = localize_batch(paths, store, out, engine="ray", workers=2, options=OPTIONS)
    finally:
        ray.shutdown()
    assert report.ok and [d.status for d in report.drives] == ["ok"] * 3 and report.engine == "ray"
    for path in paths:
        same_outputs(out / path.name, sequential / path.name)
    check_batch_files(out, report)
    no_partial_folders(out)


def test_workers_can_open_the_store_immutable(drives, sequential, tmp_path):
    """As on a cluster's other hosts: no locks, no shared memory; the batch checkpoints the store first."""
    paths, store = drives
    with PanoramaStore(store) as writer:  # leave changes in the write-ahead log
        writer.try_put_cached(writer.near(DRIVES[2].origin_lat_deg, DRIVES[2].origin_lon_deg, k=1)[0].pano_id,
                              "unused-key", b"x")
        report = localize_batch(paths[2:], store, tmp_path / "batch", workers=1, options=OPTIONS,
                                immutable_store=True)
    assert report.ok and report.store_immutable
    assert json.loads((tmp_path / "batch" / "batch.json").read_text())["store_opened"] == "read-only, immutable"
    same_outputs(tmp_path / "batch" / paths[2].name, sequential / paths[2].name)


def test_a_failing_drive_is_recorded_and_the_others_finish(drives, sequential, tmp_path, monkeypatch, capsys):
    paths, store = drives
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "dataset.json").write_text("{not json")
    out = tmp_path / "batch"
    monkeypatch.setenv(FAULT_ENV, f"raise:{paths[1].name}")  # an exception in the worker
    code = cli.main(["batch", str(paths[0]), str(paths[1]), str(broken), str(tmp_path / "missing"),
                     "--store", str(store), "--out", str(out), "--workers", "2"] + RUN_FLAGS)
    assert code == cli.EXIT_FAILURE
    printed = capsys.readouterr().out
    assert "4 drives: 1 ok, 3 failed, 0 skipped" in printed
    written = json.loads((out / "batch.json").read_text())
    by_name = {d["name"]: d for d in written["drives"]}
    assert by_name[paths[0].name]["status"] == "ok"
    same_outputs(out / paths[0].name, sequential / paths[0].name)
    assert by_name[paths[1].name]["status"] == "failed"
    assert by_name[paths[1].name]["reason"].startswith("RuntimeError: ")
    assert "_run_task" in by_name[paths[1].name]["traceback"] and by_name[paths[0].name]["traceback"] is None
    assert "dataset.json" in by_name["broken"]["reason"] and by_name["broken"]["status"] == "failed"
    assert "no such folder" in by_name["missing"]["reason"]
    assert [p.name for p in out.iterdir() if p.is_dir()] == [paths[0].name]  # nothing of the failed drives
    no_partial_folders(out)


def test_a_killed_worker_has_its_drive_retried_and_nothing_is_half_written(drives, sequential, tmp_path,
                                                                             monkeypatch):
    paths, store = drives
    monkeypatch.setenv(FAULT_ENV, f"kill:{paths[0].name}:6")  # SIGKILL once 6 rows of frames.csv are written
    out = tmp_path / "retried"
    report = localize_batch(paths[:2], store, out, workers=2, options=OPTIONS, retries=1)
    first = report.drives[0]
    assert report.ok and first.status == "ok" and first.attempts == 2
    assert first.errors == ["the worker process died (killed by SIGKILL)"]
    for path in paths[:2]:
        same_outputs(out / path.name, sequential / path.name)
    no_partial_folders(out)
    # Without retries the drive fails, with no folder of its own, and the other one is done.
    out = tmp_path / "not_retried"
    report = localize_batch(paths[:2], store, out, workers=2, options=OPTIONS, retries=0)
    assert [d.status for d in report.drives] == ["failed", "ok"] and not report.ok
    assert report.drives[0].reason == "the worker process died (killed by SIGKILL)"
    assert not (out / paths[0].name).exists() and complete_run(out / paths[1].name) is not None
    no_partial_folders(out)


def test_a_killed_ray_worker_has_its_drive_retried(drives, sequential, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install gsvloc[ray]; scripts/dev.sh does)")
    paths, store = drives
    monkeypatch.setenv(FAULT_ENV, f"kill:{paths[1].name}:6")
    out = tmp_path / "batch"
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        report = localize_batch(paths[1:2], store, out, engine="ray", workers=2, options=OPTIONS)
    finally:
        ray.shutdown()
    outcome = report.drives[0]
    assert outcome.status == "ok" and outcome.attempts == 2 and "Ray worker died" in outcome.errors[0]
    same_outputs(out / paths[1].name, sequential / paths[1].name)
    no_partial_folders(out)


def test_an_interrupted_batch_resumes(drives, sequential, tmp_path):
    """The batch's own process is killed mid-drive: the next batch removes the partial folder, skips the drive
    that was done and runs the others."""
    paths, store = drives
    out = tmp_path / "batch"
    command = [sys.executable, "-m", "gsvloc", "batch", *map(str, paths), "--store", str(store), "--out", str(out),
               "--workers", "1", "-q"] + RUN_FLAGS
    driver = subprocess.Popen(command, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and driver.poll() is None:
            partial = [p for p in out.glob(batch.PARTIAL_PREFIX + paths[1].name + "-*") if (p / "frames.csv").is_file()]
            if complete_run(out / paths[0].name) is not None and partial:
                break
            time.sleep(0.02)
        assert driver.poll() is None, "the batch ended before it could be interrupted"
        driver.send_signal(signal.SIGKILL)
    finally:
        driver.kill()
        driver.wait()
    assert partial[0].exists() and not (out / paths[1].name).exists()
    first = json.loads((out / "batch.json").read_text())
    assert [d["status"] for d in first["drives"]] == ["ok", "pending", "pending"]
    time.sleep(0.5)  # the worker dies with the batch's process (PR_SET_PDEATHSIG)
    report = localize_batch(paths, store, out, workers=2, options=OPTIONS)
    assert report.stale_removed >= 1 and not partial[0].exists()
    assert [d.status for d in report.drives] == ["skipped", "ok", "ok"] and report.ok
    assert report.drives[0].reason == "already done" and report.drives[0].timings["wall_s"] > 0
    for path in paths:
        same_outputs(out / path.name, sequential / path.name)
    assert report.throughput()["drives"] == 2
    no_partial_folders(out)
    # A third batch has nothing left to do.
    again = localize_batch(paths, store, out, options=OPTIONS)
    assert [d.status for d in again.drives] == ["skipped"] * 3 and again.ok


def test_without_ray_the_ray_engine_is_one_line_and_the_rest_works(drives, tmp_path):
    paths, store = drives
    script = textwrap.dedent(f"""
        import sys
        sys.modules["ray"] = None  # as if Ray were not installed: import ray raises ImportError
        from gsvloc import batch, cli
        try:
            batch.localize_batch([{str(paths[0])!r}], {str(store)!r}, {str(tmp_path / 'api')!r}, engine="ray")
        except ImportError as exc:
            assert "pip install gsvloc[ray]" in str(exc), exc
        else:
            raise AssertionError("no ImportError")
        code = cli.main(["batch", {str(paths[0])!r}, "--store", {str(store)!r}, "--out", {str(tmp_path / 'ray')!r},
                         "--engine", "ray"])
        assert code == cli.EXIT_USER_ERROR, code
        code = cli.main(["batch", {str(paths[0])!r}, "--store", {str(store)!r}, "--out",
                         {str(tmp_path / 'processes')!r}, "--max-frames", "4", "--workers", "1", "-q"])
        assert code == cli.EXIT_OK, code
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gsvloc batch: error: the ray engine needs Ray"), done.stderr
    assert lines[0].endswith("pip install gsvloc[ray]")
    assert not (tmp_path / "ray").exists() and not (tmp_path / "api").exists()
    assert complete_run(tmp_path / "processes" / paths[0].name) is not None


def test_drive_lists_names_and_complete_runs(tmp_path, sequential):
    (tmp_path / "a" / "x").mkdir(parents=True)
    (tmp_path / "b" / "x").mkdir(parents=True)
    (tmp_path / "c|d").mkdir()
    listing = tmp_path / "lists" / "drives.txt"
    listing.parent.mkdir()
    listing.write_text(f"# drives\n../a/x\n\n  {tmp_path / 'b' / 'x'}  \n../c|d\n../a/x\n")
    found = collect_drives([listing, tmp_path / "a" / "x", tmp_path / "new"])
    assert [d.path for d in found] == [tmp_path / "a" / "x", tmp_path / "b" / "x", tmp_path / "c|d",
                                       tmp_path / "new"]
    names = [d.name for d in found]
    assert names[0].startswith("x-") and names[1].startswith("x-") and names[0] != names[1]
    assert names[2:] == ["c_d", "new"]
    assert collect_drives([tmp_path / "a" / "x"])[0].name == "x"
    # A run folder is complete only with its summary, not interrupted, and every file it lists.
    run = tmp_path / "run"
    run.mkdir()
    for f in (sequential / "drive0").iterdir():
        (run / f.name).write_bytes(f.read_bytes())
    assert complete_run(run) is not None
    (run / "errors.png").unlink()
    assert complete_run(run) is None
    summary = json.loads((sequential / "drive0" / "summary.json").read_text())
    (run / "errors.png").write_bytes(b"")
    (run / "summary.json").write_text(json.dumps({**summary, "interrupted": True}))
    assert complete_run(run) is None
    (run / "summary.json").write_text(json.dumps(summary)[:100])
    assert complete_run(run) is None


def test_compare_runs_tells_rounding_from_a_change(sequential, tmp_path):
    reference = sequential / "drive1"
    run = tmp_path / "run"
    run.mkdir()
    for name in ("frames.csv", "updates.csv"):
        (run / name).write_bytes((reference / name).read_bytes())
    assert compare_runs(run, reference, rtol=0) == []
    lines = (run / "frames.csv").read_text().splitlines()
    header = lines[0].split(",")
    row, column = 5, header.index("t_s")
    cells = lines[row].split(",")
    value = float(cells[column])
    cells[column] = repr(value + max(1.0, value) * 1e-15)
    lines[row] = ",".join(cells)
    (run / "frames.csv").write_text("\n".join(lines) + "\n")
    assert compare_runs(run, reference) == []  # the last bits
    assert compare_runs(run, reference, rtol=0) == [
        f"frames.csv line {row + 1}, t_s: {cells[column]!r} against {repr(value)!r}"]
    cells[header.index("status")] = "coasting"
    lines[row] = ",".join(cells)
    (run / "frames.csv").write_text("\n".join(lines) + "\n")
    assert any("status: 'coasting'" in line for line in compare_runs(run, reference))
    (run / "frames.csv").write_text("\n".join(lines[:-1]) + "\n")
    assert compare_runs(run, reference)[0].startswith("frames.csv: ")


def test_bad_arguments_are_refused_before_any_work(drives, tmp_path, capsys):
    paths, store = drives
    with pytest.raises(ValueError, match="engine must be one of"):
        localize_batch(paths, store, tmp_path / "out", engine="dask")
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        localize_batch(paths, store, tmp_path / "out", workers=0)
    with pytest.raises(ValueError, match="address is for engine='ray'"):
        localize_batch(paths, store, tmp_path / "out", address="auto")
    with pytest.raises(gsvloc.io.InputError, match="unknown option"):
        localize_batch(paths, store, tmp_path / "out", options={"streetview_evry": 3})
    assert cli.main(["batch", str(paths[0]), "--store", str(tmp_path / "none.sqlite"), "--out",
                     str(tmp_path / "out")]) == cli.EXIT_USER_ERROR
    assert "no such panorama store" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    # One batch at a time per folder.
    out = tmp_path / "locked"
    out.mkdir()
    with batch._lock(out):
        with pytest.raises(gsvloc.io.InputError, match="another gsvloc batch is writing"):
            localize_batch(paths, store, out, options=OPTIONS)
