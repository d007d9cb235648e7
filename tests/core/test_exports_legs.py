"""The exports carry the legs, with a speed change where the plan's airspeed is not the aircraft's."""

from __future__ import annotations

import json

import pytest
from pymavlink import mavwp

from core.exports import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, export_plan, to_qgc_plan, to_wpl
from tests.core.test_exports import planned  # noqa: F401  (the fixture)


def test_legs_make_fewer_mission_items(planned):  # noqa: F811
    terrain, geo, result = planned
    lattice = to_qgc_plan(result.waypoints, geo, terrain.heights_m)["mission"]["items"]
    legs = to_qgc_plan(result.legs.waypoints, geo, terrain.heights_m)["mission"]["items"]
    assert len(legs) == len(result.legs.points) <= len(lattice)


def test_wpl_speed_change_read_back_by_pymavlink(planned, tmp_path):  # noqa: F811
    terrain, geo, result = planned
    path = tmp_path / "legs.waypoints"
    path.write_text(
        to_wpl(result.legs.waypoints, geo, terrain.heights_m, airspeed_mps=9.0, default_airspeed_mps=6.0)
    )
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(result.legs.waypoints) + 2  # home, the speed change, the legs
    commands = [loader.wp(n).command for n in range(loader.count())]
    assert commands[2] == MAV_CMD_DO_CHANGE_SPEED and commands.count(MAV_CMD_DO_CHANGE_SPEED) == 1
    assert loader.wp(2).param2 == pytest.approx(9.0) and loader.wp(2).param1 == 0  # airspeed, m/s
    assert commands[1] == commands[3] == MAV_CMD_NAV_WAYPOINT
    assert [loader.wp(n).seq for n in range(loader.count())] == list(range(loader.count()))


@pytest.mark.parametrize(
    "default, expected", [(6.0, 1), (9.0, 0), (None, 1)], ids=["differs", "same", "no-default"]
)
def test_qgc_speed_change_only_where_the_airspeed_differs(planned, default, expected):  # noqa: F811
    terrain, geo, result = planned
    body, _, _ = export_plan(
        "qgc-plan",
        result.legs.waypoints,
        geo,
        terrain.heights_m,
        airspeed_mps=9.0,
        default_airspeed_mps=default,
    )
    items = json.loads(body)["mission"]["items"]
    changes = [i for i in items if i["command"] == MAV_CMD_DO_CHANGE_SPEED]
    assert len(changes) == expected
    assert [i["doJumpId"] for i in items] == list(range(1, len(items) + 1))
    if changes:
        assert changes[0]["params"][1] == 9.0 and items.index(changes[0]) == 1
