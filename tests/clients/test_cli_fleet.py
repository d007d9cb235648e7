"""``downwind batch FILE.csv`` and ``downwind matrix POINTS.csv``: against the docs/fleet.md
fake (bodies sent, progress bar, CSV/JSON out, bad rows refused before anything is sent,
exit codes), then the console script against the live service, its figures checked
against single plans."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import downwind_client as dw
import httpx
import pytest
from downwind_client import cli

from tests.clients.fleet_support import FleetFake, expected_metrics
from tests.clients.support import CURL_DIR

WIND = {"interpolation": "step", "samples": [{"t_s": 0.0, "vector_mps": [1.0, 1.0, 1.0]}]}


@pytest.fixture
def fake() -> FleetFake:
    return FleetFake(step=2)


@pytest.fixture
def fleet_cli(monkeypatch: pytest.MonkeyPatch, fake: FleetFake) -> FleetFake:
    def client(args):
        c = dw.Client(
            "http://dw.test",
            http_client=httpx.Client(transport=fake.transport()),
            max_retries=args.max_retries,
        )
        c._sleep = lambda s: None  # type: ignore[method-assign]
        return c

    monkeypatch.setattr(cli, "_client", client)
    return fake


@pytest.fixture
def tid(fleet_cli: FleetFake) -> str:
    with dw.Client("http://dw.test", http_client=httpx.Client(transport=fleet_cli.transport())) as c:
        t = c.upload_terrain([[0.0, 0.0], [0.0, 0.0]])["terrain_id"]
    fleet_cli.requests.clear()
    return t


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def read_csv(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


COLUMNS = (
    "id,start_i,start_j,start_k,goal_i,goal_j,goal_k,goal_x_m,goal_y_m,goal_z_m,"
    "objective,airspeed_mps,lambda1,wind"
)
TRANSITS = (
    COLUMNS
    + """
a,0,5,6,20,17,17,,,,,,,
 b ,1,1,6,,,,50,20,60,time,7.5,0.6,
,2,2,0,9,1,6,,,,,,,
d,3.0,3,6,9,1,6,,,,distance,,,"0:2,0,0;10:-1,0,0"

"""
)


def test_batch_csv_bodies_results_and_exit(
    fleet_cli: FleetFake, tid: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = write(tmp_path / "t.csv", TRANSITS)
    out = tmp_path / "r.csv"
    argv = ["batch", str(src), "--terrain", tid, "--wind", "1,1,1", "--airspeed-mps", "5", "--out", str(out)]
    assert cli.main(argv) == 1  # one item is blocked
    err = capsys.readouterr().err
    assert "3 planned, 1 failed" in err and "1 of 4 items failed" in err and "3: start_blocked" in err
    sent = fleet_cli.bodies[-1]
    assert sent["async"] is True and sent["detail"] == "full"
    assert sent["defaults"] == {"wind": WIND, "aircraft": {"airspeed_mps": 5.0}}
    assert sent["items"] == [
        {"id": "a", "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}},
        {
            "id": "b",
            "start": {"index": [1, 1, 6]},
            "goal": {"position_m": [50.0, 20.0, 60.0]},
            "objective": "time",
            "weights": {"lambda1": 0.6, "lambda2": pytest.approx(0.4)},
            "aircraft": {"airspeed_mps": 7.5},
        },
        {"id": "3", "start": {"index": [2, 2, 0]}, "goal": {"index": [9, 1, 6]}},
        {
            "id": "d",
            "start": {"index": [3, 3, 6]},
            "goal": {"index": [9, 1, 6]},
            "objective": "distance",
            "wind": {
                "interpolation": "step",
                "samples": [
                    {"t_s": 0.0, "vector_mps": [2.0, 0.0, 0.0]},
                    {"t_s": 10.0, "vector_mps": [-1.0, 0, 0]},
                ],
            },
        },
    ]
    assert [r.url.path for r in fleet_cli.requests][0] == "/v1/plans/batch"
    assert all(r.url.path.startswith("/v1/jobs/") for r in fleet_cli.requests[1:])
    rows = read_csv(out.read_text())
    assert list(rows[0]) == list(dw._tables.BATCH_COLUMNS)
    assert [r["id"] for r in rows] == ["a", "b", "3", "d"]
    assert [r["ok"] for r in rows] == ["true", "true", "false", "true"]
    blocked = rows[2]
    assert blocked["code"] == "start_blocked" and blocked["plan_id"] == "" and blocked["length_m"] == ""
    # The figures are the transit's own: recomputed, airspeed from the row, else from --airspeed-mps.
    for row, (start, goal, airspeed) in zip(
        [rows[0], rows[1], rows[3]],
        [
            ({"index": [0, 5, 6]}, {"index": [20, 17, 17]}, 5.0),
            ({"index": [1, 1, 6]}, {"position_m": [50, 20, 60]}, 7.5),
            ({"index": [3, 3, 6]}, {"index": [9, 1, 6]}, 5.0),
        ],
        strict=True,
    ):
        length, time_s, energy = expected_metrics(start, goal, {"airspeed_mps": airspeed})
        assert float(row["length_m"]) == pytest.approx(length)
        assert float(row["flight_time_s"]) == pytest.approx(time_s)
        assert float(row["distance_energy_j"]) == pytest.approx(energy)
        assert row["code"] == "" and row["plan_id"].startswith("p_")


def test_batch_progress_bar_and_json_out(
    fleet_cli: FleetFake, tid: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = "\n".join(f"r{n},{n},1,6,9,9,6" for n in range(5))
    src = write(tmp_path / "t.csv", "id,start_i,start_j,start_k,goal_i,goal_j,goal_k\n" + rows + "\n")
    out = tmp_path / "r.json"
    argv = ["--progress", "batch", str(src), "--terrain", tid, "--detail", "summary", "--out", str(out)]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "job j_0001 queued" in err and "planning" in err and "5/5" in err and "5 planned, 0 failed" in err
    body = json.loads(out.read_text())
    assert body["count"] == 5 and [r["id"] for r in body["results"]] == [f"r{n}" for n in range(5)]
    assert set(body["results"][0]) == {"id", "ok", "plan_id", "metrics", "search"}
    assert fleet_cli.bodies[-1]["detail"] == "summary"
    # --sync: one POST without "async", the same results, no job polled; CSV on standard output.
    fleet_cli.requests.clear()
    assert cli.main(["batch", str(src), "--terrain", tid, "--detail", "summary", "--sync"]) == 0
    captured = capsys.readouterr()
    assert [r.url.path for r in fleet_cli.requests] == ["/v1/plans/batch"]
    assert "async" not in fleet_cli.bodies[-1] and "job" not in captured.err
    printed = read_csv(captured.out)
    assert [r["plan_id"] for r in printed] == [r["plan_id"] for r in body["results"]]
    assert cli.main(["batch", str(src), "--terrain", tid, "--sync", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["succeeded"] == 5


def test_batch_row_overrides_complete_the_defaults(
    fleet_cli: FleetFake, tid: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An item's aircraft or wind replaces the default's whole on the service, so the CLI
    completes a row's power_w with the default airspeed, its interpolation with the default wind."""
    src = write(
        tmp_path / "t.csv",
        "start_x_m,start_y_m,start_z_m,goal_lon,goal_lat,goal_alt_m,goal_alt_ref,power_w,interpolation,"
        "lambda2,compare_classic,max_expansions,neighborhood\n"
        "0,50,60,8.5,47.1,30,amsl,120,linear,0.25,yes,900,full26\n"
        "0,50,60,8.5,47.1,30,,,,,,,\n",
    )
    argv = ["batch", str(src), "--terrain", tid, "--sync", "--wind", "0:1,1,1;20:-1,1,0"]
    assert cli.main([*argv, "--airspeed-mps", "7", "--max-expansions", "50000", "--json"]) == 0
    capsys.readouterr()
    sent = fleet_cli.bodies[-1]
    assert (
        sent["defaults"]["aircraft"] == {"airspeed_mps": 7.0} and sent["defaults"]["max_expansions"] == 50000
    )
    first, second = sent["items"]
    assert first["aircraft"] == {"airspeed_mps": 7.0, "power_w": 120.0}
    assert first["wind"] == {**sent["defaults"]["wind"], "interpolation": "linear"}
    assert first["weights"] == {"lambda1": 0.75, "lambda2": 0.25}
    assert (first["compare_classic"], first["max_expansions"], first["neighborhood"]) == (True, 900, "full26")
    assert first["goal"] == {"lonlat": [8.5, 47.1], "alt_m": 30.0, "alt_ref": "amsl"}
    assert second == {
        "id": "2",
        "start": {"position_m": [0.0, 50.0, 60.0]},
        "goal": {"lonlat": [8.5, 47.1], "alt_m": 30.0},
    }


HEADER = "id,start_i,start_j,start_k,goal_i,goal_j,goal_k"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (HEADER + "\na,0,5,6,20,17,x\n", "row 1 (line 2), column 'goal_k': 'x' is not a number"),
        (HEADER + "\na,0,5,6,20,17,17\nb,0,5,,20,17,17\n", "row 2 (line 3), column 'start_k': empty"),
        (HEADER + "\na,0,5,6.5,20,17,17\n", "column 'start_k': '6.5' is not an integer"),
        (HEADER + "\na,0,5,nan,20,17,17\n", "column 'start_k': 'nan' is not a finite number"),
        ("id,start_i,start_j,goal_i,goal_j,goal_k\na,0,5,20,17,17\n", "no column 'start_k'"),
        ("id,goal_i,goal_j,goal_k\na,20,17,17\n", "no start columns: give start_i,start_j,start_k or"),
        (HEADER + "\n,,,,20,17,17\n", "row 1 (line 2): no start; fill start_i,start_j,start_k"),
        (HEADER + ",start_x_m,start_y_m,start_z_m\na,0,5,6,20,17,17,1,2,3\n", "the start is given twice"),
        (HEADER + "\na,0,5,6,20,17,17\na,1,5,6,20,17,17\n", "row 2 (line 3), column 'id': 'a' is already"),
        (HEADER + ",speed\na,0,5,6,20,17,17,3\n", "unknown column 'speed'"),
        (
            HEADER + ",objective\na,0,5,6,20,17,17,fastest\n",
            "'fastest' is not one of weighted, time, distance",
        ),
        (HEADER + ",wind\na,0,5,6,20,17,17,1;2\n", "column 'wind': expected three comma-separated"),
        (
            HEADER + ",airspeed_mps\na,0,5,6,20,17,17,fast\n",
            "column 'airspeed_mps': expected an airspeed 'V', a choice 'V1,V2,...' or a range",
        ),
        (HEADER + "\na,0,5,6,20,17,17,9\n", "row 1 (line 2) has 8 values, the header 7 columns"),
        (HEADER + "\n", "a header but no rows"),
        ("", "empty file"),
    ],
)
def test_batch_bad_rows_exit_2_nothing_sent(
    fleet_cli: FleetFake,
    tid: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    text: str,
    message: str,
) -> None:
    src = write(tmp_path / "t.csv", text)
    assert cli.main(["batch", str(src), "--terrain", tid]) == 2
    err = capsys.readouterr().err
    assert message in err and str(src) in err, err
    assert fleet_cli.requests == []


def test_usage_errors_exit_2(
    fleet_cli: FleetFake, tid: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = write(tmp_path / "t.csv", HEADER + "\na,0,5,6,20,17,17\n")
    assert cli.main(["batch", str(src), "--terrain", tid, "--out", str(tmp_path / "r.txt")]) == 2
    assert "write FILE.csv or FILE.json" in capsys.readouterr().err
    pts = write(tmp_path / "p.csv", "id,i,j\nA,0,5\n")
    assert cli.main(["matrix", str(pts), "--terrain", tid]) == 2
    assert "no column 'k'" in capsys.readouterr().err
    assert fleet_cli.requests == []
    assert cli.main(["batch", str(tmp_path / "missing.csv"), "--terrain", tid]) == 2  # as the help says


def test_failed_job_and_unknown_terrain_exit_1(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = FleetFake(step=1, fail_after=2)
    monkeypatch.setattr(
        cli,
        "_client",
        lambda args: dw.Client("http://dw.test", http_client=httpx.Client(transport=fake.transport())),
    )
    fake.terrains["t_1"] = {"meta": {}, "body": {}}
    src = write(tmp_path / "t.csv", HEADER + "\na,0,5,6,20,17,17\nb,1,5,6,20,17,17\n")
    assert cli.main(["batch", str(src), "--terrain", "t_1", "--poll-s", "0"]) == 1
    assert "job_failed: job j_0001 failed: unavailable: the store went away" in capsys.readouterr().err
    assert cli.main(["batch", str(src), "--terrain", "t_nope", "--sync"]) == 1
    assert "404 terrain_not_found" in capsys.readouterr().err


def test_ctrl_c_cancels_the_job(
    fleet_cli: FleetFake,
    tid: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def interrupted(self, job, **kw):
        self.get_job(job)
        raise KeyboardInterrupt

    monkeypatch.setattr(dw.Client, "wait_for_job", interrupted)
    src = write(tmp_path / "t.csv", HEADER + "\na,0,5,6,20,17,17\n")
    assert cli.main(["batch", str(src), "--terrain", tid]) == 130
    assert "interrupted; cancelled job j_0001" in capsys.readouterr().err
    assert fleet_cli.requests[-1].method == "DELETE" and fleet_cli.jobs["j_0001"]["state"] == "cancelled"


POINTS = "id,i,j,k,x_m,y_m,z_m\nA,0,5,6,,,\nB,20,17,17,,,\nC,,,,40,40,60\nX,3,3,0,,,\n"


def test_matrix_long_form_csv(
    fleet_cli: FleetFake, tid: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = write(tmp_path / "p.csv", POINTS)
    out = tmp_path / "m.csv"
    argv = ["--progress", "matrix", str(src), "--terrain", tid, "--objective", "time", "--wind", "1,1,1"]
    assert cli.main([*argv, "--airspeed-mps", "8", "--max-expansions", "7000", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "matrix" in err and "16/16" in err and "4 x 4 pairs, 7 without a result; method one_to_many" in err
    sent = fleet_cli.bodies[-1]
    assert sent == {
        "terrain_id": tid,
        "points": [
            {"index": [0, 5, 6]},
            {"index": [20, 17, 17]},
            {"position_m": [40.0, 40.0, 60.0]},
            {"index": [3, 3, 0]},
        ],
        "wind": WIND,
        "objective": "time",
        "aircraft": {"airspeed_mps": 8.0},
        "max_expansions": 7000,
        "method": "auto",
        "async": True,
    }
    rows = read_csv(out.read_text())
    assert list(rows[0]) == list(dw._tables.MATRIX_COLUMNS) and len(rows) == 16
    points = {"A": {"index": [0, 5, 6]}, "B": {"index": [20, 17, 17]}, "C": {"position_m": [40, 40, 60]}}
    for row in rows:
        if "X" in (row["source"], row["destination"]):
            assert row["flight_time_s"] == "" and row["code"] in ("start_blocked", "goal_blocked")
            continue
        length, time_s, energy = expected_metrics(
            points[row["source"]], points[row["destination"]], {"airspeed_mps": 8}
        )
        assert float(row["length_m"]) == pytest.approx(length) and float(
            row["flight_time_s"]
        ) == pytest.approx(time_s)
        assert float(row["distance_energy_j"]) == pytest.approx(energy) and row["code"] == ""
    assert [(r["source"], r["destination"]) for r in rows[:5]] == [
        ("A", "A"),
        ("A", "B"),
        ("A", "C"),
        ("A", "X"),
        ("B", "A"),
    ]


def test_matrix_destinations_sync_json(
    fleet_cli: FleetFake, tid: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = write(tmp_path / "s.csv", "i,j,k\n0,5,6\n1,5,6\n")
    dst = write(tmp_path / "d.csv", "id,lon,lat,alt_m,alt_ref\nfarm,0.01,0.02,60,agl\nbarn,0.03,0.02,60,\n")
    out = tmp_path / "m.json"
    argv = [
        "matrix",
        str(src),
        "--terrain",
        tid,
        "--destinations",
        str(dst),
        "--method",
        "pairwise",
        "--sync",
    ]
    assert cli.main([*argv, "--out", str(out)]) == 0
    capsys.readouterr()
    sent = fleet_cli.bodies[-1]
    assert sent["sources"] == [{"index": [0, 5, 6]}, {"index": [1, 5, 6]}] and "async" not in sent
    assert sent["destinations"] == [
        {"lonlat": [0.01, 0.02], "alt_m": 60.0, "alt_ref": "agl"},
        {"lonlat": [0.03, 0.02], "alt_m": 60.0},
    ]
    assert sent["method"] == "pairwise" and [r.url.path for r in fleet_cli.requests] == ["/v1/matrix"]
    assert "path" not in sent  # the service's default, the lattice path
    assert cli.main([*argv, "--path", "legs", "--out", str(out)]) == 0
    capsys.readouterr()
    assert fleet_cli.bodies[-1]["path"] == "legs"
    body = json.loads(out.read_text())
    assert body["method"] == "pairwise" and len(body["length_m"]) == 2 and len(body["length_m"][0]) == 2
    assert body["length_m"][0][0] == pytest.approx(math.dist([0, 50, 60], [10, 20, 60]))
    assert cli.main(argv) == 0  # standard output: CSV, ids from the files (row numbers where none)
    rows = read_csv(capsys.readouterr().out)
    assert [(r["source"], r["destination"]) for r in rows] == [
        ("1", "farm"),
        ("1", "barn"),
        ("2", "farm"),
        ("2", "barn"),
    ]
    assert float(rows[3]["length_m"]) == pytest.approx(body["length_m"][1][1])


# -- the console script against the live service ----------------------------------------------------
def downwind(url: str, *args: str) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("downwind")
    assert exe, "the downwind console script is not installed (pip install -e ./clients/python)"
    env = {**os.environ, "DOWNWIND_URL": url, "COLUMNS": "120"}
    return subprocess.run([exe, *args], capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="module")
def live(service_url: str):
    probe = httpx.post(service_url + "/v1/plans/batch", json={}, timeout=30)
    if probe.status_code == 404 and probe.json().get("code") == "not_found":
        pytest.skip("the live service has no POST /v1/plans/batch yet (service/routes_fleet.py)")
    heights = json.loads((CURL_DIR / "terrain-paper-21.json").read_text())["heights_m"]
    with dw.Client(service_url, timeout=120) as c:
        yield service_url, c, c.upload_terrain(heights)["terrain_id"]


LIVE_CSV = (
    COLUMNS
    + """
down,0,5,6,20,17,17,,,,,,,
var,4,4,7,19,19,14,,,,time,,,"0:1,1,1;20:-1,1,0"
pos,2,2,6,,,,150,90,130,,8,0.6,
bad,0,5,0,20,17,17,,,,,,,
"""
)
LIVE_SINGLE = {
    "down": ((0, 5, 6), (20, 17, 17), {}),
    "var": ((4, 4, 7), (19, 19, 14), {"objective": "time", "wind": "0:1,1,1;20:-1,1,0"}),
    "pos": ((2, 2, 6), {"position_m": [150, 90, 130]}, {"airspeed_mps": 8, "lambdas": (0.6, 0.4)}),
}


@pytest.mark.parametrize("mode", ["async", "sync"])
def test_live_batch_csv_equals_single_plans(live, tmp_path: Path, mode: str) -> None:
    url, c, tid = live
    src = write(tmp_path / "t.csv", LIVE_CSV)
    out = tmp_path / "r.csv"
    flags = ["--wind", "1,1,1", "--neighborhood", "full26", "--out", str(out)]
    proc = downwind(
        url,
        "--progress",
        "batch",
        str(src),
        "--terrain",
        tid,
        *flags,
        *(["--sync"] if mode == "sync" else []),
    )
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "3 planned, 1 failed" in proc.stderr and "bad: start_blocked" in proc.stderr
    if mode == "async":
        assert "4/4" in proc.stderr and "job j_" in proc.stderr
    rows = {r["id"]: r for r in read_csv(out.read_text())}
    assert list(rows) == ["down", "var", "pos", "bad"]
    for item_id, (start, goal, overrides) in LIVE_SINGLE.items():
        kwargs = {"wind": "1,1,1", "neighborhood": "full26", **overrides}
        single = c.plan(tid, start, goal, **kwargs)["metrics"]
        row = rows[item_id]
        assert row["ok"] == "true" and row["code"] == "", row
        for key in ("length_m", "flight_time_s", "distance_energy_j"):
            assert float(row[key]) == pytest.approx(single[key], rel=1e-12), (item_id, key)
        assert c.get_plan(row["plan_id"])["metrics"]["length_m"] == pytest.approx(float(row["length_m"]))
    with pytest.raises(dw.StartBlockedError):
        c.plan(tid, (0, 5, 0), (20, 17, 17), wind="1,1,1", neighborhood="full26")
    assert rows["bad"]["code"] == "start_blocked" and rows["bad"]["ok"] == "false"


def test_live_matrix_csv_equals_single_plans(live, tmp_path: Path) -> None:
    url, c, tid = live
    src = write(
        tmp_path / "p.csv", "id,i,j,k,x_m,y_m,z_m\nA,0,5,6,,,\nB,20,17,17,,,\nC,,,,40,40,70\nX,0,5,0,,,\n"
    )
    dst = write(tmp_path / "d.csv", "id,i,j,k\nB,20,17,17\nD,19,19,14\n")
    out = tmp_path / "m.csv"
    fields = ["--wind", "0:1,1,1;20:-1,1,0", "--objective", "time"]
    proc = downwind(url, "--progress", "matrix", str(src), "--terrain", tid, *fields, "--out", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "16/16" in proc.stderr and "4 x 4 pairs, 7 without a result" in proc.stderr
    points = {"A": (0, 5, 6), "B": (20, 17, 17), "C": {"position_m": [40, 40, 70]}}
    rows = read_csv(out.read_text())
    assert len(rows) == 16
    for row in rows:
        if "X" in (row["source"], row["destination"]):
            assert row["length_m"] == "" and row["code"] in ("start_blocked", "goal_blocked"), row
            continue
        single = c.plan(  # a matrix cell is the lattice path's figures (docs/fleet.md)
            tid,
            points[row["source"]],
            points[row["destination"]],
            wind="0:1,1,1;20:-1,1,0",
            objective="time",
            path="waypoints",
        )["metrics"]
        for key in ("flight_time_s", "distance_energy_j", "length_m"):
            assert float(row[key]) == pytest.approx(single[key], rel=1e-9, abs=1e-9), (row, key)
    json_out = tmp_path / "m.json"
    proc = downwind(
        url,
        "matrix",
        str(src),
        "--terrain",
        tid,
        "--destinations",
        str(dst),
        *fields,
        "--sync",
        "--out",
        str(json_out),
    )
    assert proc.returncode == 0, proc.stderr
    body = json.loads(json_out.read_text())
    assert len(body["flight_time_s"]) == 4 and len(body["flight_time_s"][0]) == 2
    by_pair = {(r["source"], r["destination"]): r for r in rows}
    assert body["flight_time_s"][0][0] == pytest.approx(float(by_pair[("A", "B")]["flight_time_s"]), rel=1e-9)
    single = c.plan(
        tid, (0, 5, 6), (19, 19, 14), wind="0:1,1,1;20:-1,1,0", objective="time", path="waypoints"
    )
    assert body["flight_time_s"][0][1] == pytest.approx(single["metrics"]["flight_time_s"], rel=1e-9)


def test_live_matrix_at_several_airspeeds_says_which_each_pair_chose(live, tmp_path: Path) -> None:
    url, c, tid = live
    src = write(tmp_path / "p.csv", "id,i,j,k\nA,0,5,6\nB,20,17,17\nD,19,19,14\n")
    out = tmp_path / "m.csv"
    fields = ["--wind", "0:1,1,1;20:-1,1,0", "--objective", "time", "--profile", "zeng2019_quad"]
    proc = downwind(
        url, "matrix", str(src), "--terrain", tid, *fields, "--airspeed-mps", "6:14:4", "--out", str(out)
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = read_csv(out.read_text())
    assert list(rows[0]) == [*dw._tables.MATRIX_COLUMNS[:-1], "energy_wh", "airspeed_mps", "code"]
    points = {"A": (0, 5, 6), "B": (20, 17, 17), "D": (19, 19, 14)}
    for row in rows:
        single = c.plan(
            tid,
            points[row["source"]],
            points[row["destination"]],
            wind="0:1,1,1;20:-1,1,0",
            objective="time",
            path="waypoints",
            aircraft={"profile": "zeng2019_quad"},
            airspeed_mps={"min_mps": 6, "max_mps": 14, "step_mps": 4},
        )
        assert float(row["airspeed_mps"]) == single["aircraft"]["airspeed_mps"], row
        for key in ("flight_time_s", "energy_wh", "length_m"):
            assert float(row[key]) == pytest.approx(single["metrics"][key], rel=1e-9, abs=1e-9), (row, key)


def test_live_batch_rows_choose_their_airspeed_and_say_which(live, tmp_path: Path) -> None:
    """A row's airspeed_mps may be a quoted choice or a range, as --airspeed-mps: the item is planned
    at its best, and the CSV gives the airspeed planned and the energy, each the single plan's."""
    url, c, tid = live
    src = write(
        tmp_path / "t.csv",
        "id,start_i,start_j,start_k,goal_i,goal_j,goal_k,airspeed_mps\n"
        'choice,0,5,6,20,17,17,"6,10,14"\n'
        "range,4,4,7,19,19,14,6:14:4\n"
        "one,4,4,7,19,19,14,8\n"
        "bad,4,4,7,19,19,14,6:fast\n",
    )
    flags = ["--terrain", tid, "--objective", "time", "--profile", "zeng2019_quad", "--wind", "1,1,1"]
    refused = downwind(url, "batch", str(src), *flags)
    assert refused.returncode == 2 and "airspeed_mps" in refused.stderr and "6:fast" in refused.stderr
    src.write_text("\n".join(src.read_text().splitlines()[:-1]) + "\n")
    out = tmp_path / "r.csv"
    proc = downwind(url, "batch", str(src), *flags, "--sync", "--out", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = {r["id"]: r for r in read_csv(out.read_text())}
    columns = list(dw._tables.BATCH_COLUMNS)
    assert list(rows["one"]) == columns[:-2] + ["energy_wh", "airspeed_mps"] + columns[-2:]
    asked = {
        "choice": ((0, 5, 6), (20, 17, 17), [6, 10, 14]),
        "range": ((4, 4, 7), (19, 19, 14), {"min_mps": 6, "max_mps": 14, "step_mps": 4}),
        "one": ((4, 4, 7), (19, 19, 14), 8),
    }
    for item_id, (start, goal, airspeed) in asked.items():
        single = c.plan(
            tid,
            start,
            goal,
            objective="time",
            wind="1,1,1",
            aircraft={"profile": "zeng2019_quad"},
            airspeed_mps=airspeed,
        )
        assert float(rows[item_id]["airspeed_mps"]) == single["aircraft"]["airspeed_mps"], item_id
        assert float(rows[item_id]["energy_wh"]) == pytest.approx(single["metrics"]["energy_wh"], rel=1e-12)
