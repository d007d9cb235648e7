"""Tenants: keys map to tenants, and a tenant sees, plans on and deletes only its own terrains, plans
and jobs, on every endpoint; an admin key sees all.  On the in-process store and on real Redis."""

from __future__ import annotations

import asyncio

import pytest

from service.auth import KeyTable

PAPER = {"start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}}
A, B, ROOT = {"X-API-Key": "key-a"}, {"Authorization": "Bearer key-b"}, {"X-API-Key": "root-key"}


async def setup(make_app, store_kind, paper_heights):
    app = await make_app(store_kind, api_keys=["farm_a:key-a", "farm_b:key-b"], admin_keys=["root-key"])
    c = app.client
    up = await c.post("/v1/terrains", json={"heights_m": paper_heights}, headers=A)
    assert up.status_code == 201, up.text
    plan = await c.post("/v1/plans", json={"terrain_id": up.json()["terrain_id"], **PAPER}, headers=A)
    assert plan.status_code == 200, plan.text
    return app, up.json()["terrain_id"], plan.json()["plan_id"]


async def poll(c, url, headers):
    for _ in range(600):
        job = (await c.get(url, headers=headers)).json()
        if job["state"] in ("done", "failed", "cancelled"):
            return job
        await asyncio.sleep(0.05)
    raise AssertionError(f"{url} did not finish")


async def test_another_tenant_meets_404_on_every_endpoint(make_app, store_kind, paper_heights):
    app, tid, pid = await setup(make_app, store_kind, paper_heights)
    c = app.client
    matrix = {"terrain_id": tid, "points": [PAPER["start"], PAPER["goal"]]}
    batch = {"terrain_id": tid, "items": [{"id": "x", **PAPER}]}
    job = (await c.post("/v1/matrix", json={**matrix, "async": True}, headers=A)).json()
    assert (await poll(c, f"/v1/jobs/{job['job_id']}", A))["state"] == "done"
    strangers = [
        ("GET", f"/v1/terrains/{tid}", None, "terrain_not_found"),
        ("GET", f"/v1/terrains/{tid}/heights", None, "terrain_not_found"),
        ("POST", "/v1/plans", {"terrain_id": tid, **PAPER}, "terrain_not_found"),
        ("GET", f"/v1/plans/{pid}", None, "plan_not_found"),
        ("GET", f"/v1/plans/{pid}/export?format=geojson", None, "plan_not_found"),
        ("GET", f"/v1/plans/{pid}/view", None, "plan_not_found"),
        ("POST", "/v1/plans/batch", batch, "terrain_not_found"),
        ("POST", "/v1/plans/batch", {**batch, "async": True}, "terrain_not_found"),
        ("POST", "/v1/matrix", matrix, "terrain_not_found"),
        ("POST", "/v1/matrix", {**matrix, "async": True}, "terrain_not_found"),
        ("GET", f"/v1/jobs/{job['job_id']}", None, "job_not_found"),
        ("DELETE", f"/v1/jobs/{job['job_id']}", None, "job_not_found"),
        ("DELETE", f"/v1/terrains/{tid}", None, "terrain_not_found"),
    ]
    for method, url, body, code in strangers:
        r = await c.request(method, url, json=body, headers=B)
        assert (r.status_code, r.json()["code"]) == (404, code), (method, url, r.text)
    # Nothing of farm_a's changed: its owner still reads all of it, and so does the admin.
    for headers in (A, ROOT):
        assert (await c.get(f"/v1/terrains/{tid}", headers=headers)).status_code == 200
        assert (await c.get(f"/v1/plans/{pid}", headers=headers)).json()["plan_id"] == pid
        assert (await c.get(f"/v1/jobs/{job['job_id']}", headers=headers)).json()["state"] == "done"
    assert (await c.get(f"/v1/plans/{pid}/export?format=geojson", headers=A)).status_code == 200


async def test_one_dem_two_tenants_two_terrains(make_app, store_kind, paper_heights):
    app, tid_a, _ = await setup(make_app, store_kind, paper_heights)
    c = app.client
    up_b = await c.post("/v1/terrains", json={"heights_m": paper_heights}, headers=B)
    assert up_b.status_code == 201 and up_b.json()["created"] is True
    tid_b = up_b.json()["terrain_id"]
    assert tid_b != tid_a and "tenant" not in up_b.json()  # the owner is not part of the response
    assert (await c.delete(f"/v1/terrains/{tid_b}", headers=B)).status_code == 204
    assert (await c.get(f"/v1/terrains/{tid_a}", headers=A)).status_code == 200  # a's is untouched
    # A job's plans belong to the tenant that submitted it.
    batch = {"terrain_id": tid_a, "items": [{"id": "x", **PAPER}], "async": True}
    job = (await c.post("/v1/plans/batch", json=batch, headers=A)).json()
    done = await poll(c, f"/v1/jobs/{job['job_id']}", A)
    plan_id = done["result"]["results"][0]["plan_id"]
    assert (await c.get(f"/v1/plans/{plan_id}", headers=A)).status_code == 200
    assert (await c.get(f"/v1/plans/{plan_id}", headers=B)).status_code == 404
    # The admin deletes anyone's.
    assert (await c.delete(f"/v1/terrains/{tid_a}", headers=ROOT)).status_code == 204
    assert (await c.get(f"/v1/terrains/{tid_a}", headers=A)).status_code == 404


async def test_without_keys_everyone_is_one_tenant(make_app, paper_heights):
    app = await make_app("memory")
    c = app.client
    tid = (await c.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    assert tid == "t_ac7ed1e6e0652b71de4f6de3"  # the content id of an open service is unchanged
    assert (await c.post("/v1/plans", json={"terrain_id": tid, **PAPER})).status_code == 200


def test_key_table(tmp_path):
    keys_file = tmp_path / "keys"
    keys_file.write_text("# farm keys\nfarm_c:key-c  # the third farm\n\n")
    table = KeyTable.from_settings(["farm_a:key-a", "plain-key"], keys_file, ["root"])
    assert table.caller("key-a").tenant == "farm_a" and not table.caller("key-a").admin
    assert table.caller("plain-key").tenant == "default"
    assert table.caller("key-c").tenant == "farm_c"
    assert table.caller("root").admin and table.caller("nope") is None and table.caller(None) is None
    assert KeyTable([]).caller(None).admin  # an open service: one caller, who sees everything
    with pytest.raises(ValueError, match="tenant:key"):
        KeyTable([":no-tenant"])
