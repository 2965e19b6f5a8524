"""``funnelpilot replay DIR_OR_GLOB... --jobs N`` and ``--dask local`` (issue 18): a fleet of short logs (the mock's
own identification flights, sitl_mock.excite), names that collide in different folders, and a bad log that is a
row with its error, never a stop."""

from __future__ import annotations

import csv
import dataclasses
import json

import pytest

from funnelpilot.config import load_config
from funnelpilot.replay.cli import main
from funnelpilot.replay.fleet import expand
from sitl_mock.excite import excite
from sitl_mock.settings import settings_from_config


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """dir/a/flight.tlog, dir/b/flight.tlog (the same name), dir/c.tlog, dir/broken.tlog (not a log)."""
    root = tmp_path_factory.mktemp("fleet")
    settings = settings_from_config(load_config(None), "px4")
    for i, rel in enumerate(("a/flight.tlog", "b/flight.tlog", "c.tlog")):
        path = root / "logs" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(excite(dataclasses.replace(settings), duration_s=4.5, step_rad_s=0.3, seed=i))
    (root / "logs" / "broken.tlog").write_bytes(b"not a telemetry log\n" * 20)
    (root / "logs" / "notes.txt").write_text("not a log, not searched\n")
    return root


def read_rows(out):
    with open(out / "fleet.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    lines = [json.loads(line) for line in (out / "fleet.jsonl").read_text().splitlines()]
    return rows, lines


def check_fleet(out, logs) -> None:
    rows, lines = read_rows(out)
    assert len(rows) == len(lines)
    by_log: dict = {}
    for r in rows:
        by_log.setdefault(r["log"], []).append(r)
    assert sorted(by_log) == sorted(str(p) for p in logs)
    broken = by_log[str(logs[-1])]
    assert len(broken) == 1 and "no ATTITUDE message" in broken[0]["error"]
    for path in logs[:-1]:
        mine = by_log[str(path)]
        assert mine[0]["segment"] == "log" and mine[0]["error"] == ""
        assert [r["mode"] for r in mine[1:]] == ["POSCTL", "OFFBOARD"]  # a row per segment
        assert [r["used"] for r in mine[1:]] == ["False", "True"]
        assert float(mine[0]["delta_hat_rms_roll_rad_s2"]) > 0 and float(mine[0]["t_r_roll_s"]) > 0
    names = sorted(p.name for p in out.glob("*.csv") if p.name != "fleet.csv")
    assert names == ["a__flight_tlog.csv", "b__flight_tlog.csv", "c_tlog.csv"]  # the colliding names kept apart


def test_expand_folders_and_patterns(fleet):
    logs = fleet / "logs"
    paths, errors = expand([str(logs), str(logs / "*.tlog"), str(logs / "nothing-*.ulg")])
    assert paths == [str(logs / n) for n in ("a/flight.tlog", "b/flight.tlog", "broken.tlog", "c.tlog")]
    assert errors == [{"path": str(logs / "nothing-*.ulg"), "error": f"no file matches {logs / 'nothing-*.ulg'}"}]


def test_a_fleet_on_two_processes_gives_a_row_per_log_and_segment(fleet, tmp_path, capfd):
    out = tmp_path / "out"
    rc = main([str(fleet / "logs"), "--jobs", "2", "--out", str(out), "--no-progress"])
    stdout, err = capfd.readouterr()
    assert rc == 2  # one log could not be replayed; the others were
    assert "broken.tlog: no ATTITUDE message" in err and "Traceback" not in err
    logs = [fleet / "logs" / n for n in ("a/flight.tlog", "b/flight.tlog", "c.tlog", "broken.tlog")]
    check_fleet(out, logs)
    assert "3 of 4 logs replayed" in stdout


def test_a_fleet_prints_json_lines(fleet, tmp_path, capfd):
    rc = main([str(fleet / "logs" / "*.tlog"), "--jobs", "1", "--out", str(tmp_path), "--no-progress", "--json"])
    stdout, _ = capfd.readouterr()
    assert rc == 2
    rows = [json.loads(line) for line in stdout.splitlines()]
    assert {r["log"] for r in rows} == {str(fleet / "logs" / n) for n in ("broken.tlog", "c.tlog")}
    assert rows == [json.loads(line) for line in (tmp_path / "fleet.jsonl").read_text().splitlines()]


def test_a_fleet_on_a_dask_cluster_at_an_address(fleet, tmp_path, capfd):
    """``--dask ADDRESS``: a cluster started apart (here in this process, one worker thread, so that the test does
    not wait for worker processes to import everything; ``--dask local`` starts worker processes, as
    benchmarks/replay_fleet.py measures)."""
    distributed = pytest.importorskip("dask.distributed", reason="the fleet extra (dask[distributed]) is not installed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as c:
        out = tmp_path / "out"
        rc = main([str(fleet / "logs"), "--dask", c.scheduler_address, "--out", str(out), "--no-progress"])
    _, err = capfd.readouterr()
    assert rc == 2, err
    logs = [fleet / "logs" / n for n in ("a/flight.tlog", "b/flight.tlog", "c.tlog", "broken.tlog")]
    check_fleet(out, logs)
