"""prehend_client against a real coordinator and real workers."""

from __future__ import annotations

import time

import pytest

import prehend_client


def test_submit_follow_progress_to_the_end_then_status_and_results(system, workers):
    c = system.client
    spec = {"name": "py-smoke", "kind": "smoke", "seed": 3, "trials": 40}
    st = c.submit(spec)
    id = st["id"]
    assert st["state"] == "queued" and st["total"] == 40 and st["name"] == "py-smoke"
    # Subscribe before any worker exists, so that every trial's point must reach us.
    stream = c.progress(id, timeout=120)
    workers("w-a", "w-b")
    events = list(stream)
    assert events, "no progress event"
    assert events[-1]["state"] == "done", events[-1]
    done = [e["done"] for e in events]
    assert done == sorted(done), f"done went backwards: {done}"
    assert events[-1]["done"] == 40
    points = [p for e in events for p in e["points"]]

    status = c.status(id)
    assert status["state"] == "done"
    assert (status["done"], status["total"], status["failed"]) == (40, 40, 0)
    assert status["spec"]["seed"] == 3 and status["spec"]["trials"] == 40
    assert status["kind"] == "smoke" and status["phases"] == ["trials"]
    assert 0.0 < status["scores"]["settled_fraction"] <= 1.0
    assert any(e["id"] == id for e in c.experiments())

    results = c.results(id)
    assert len(results) == 40
    # Read in pages, the same items in the same order.
    pages = list(c.results_pages(id, page_size=7))
    assert [len(p) for p in pages] == [7, 7, 7, 7, 7, 5]
    assert [r for p in pages for r in p] == results
    assert all(r["state"] == "done" for r in results)
    assert sorted(r["seq"] for r in results) == sorted({r["seq"] for r in results})
    assert {r["worker"] for r in results} <= {"w-a", "w-b"}
    shapes = {r["outcome"]["smoke"]["shape"] for r in results}
    assert shapes <= {"box", "cylinder", "prism"} and shapes

    # Every streamed curve point is exactly one trial of the results, none lost, none twice.
    streamed = sorted((p["series"], p["x"], p["y"]) for p in points)
    from_results = sorted((s, x, y) for s, pts in curves_from_results(results).items() for x, y in pts)
    assert len(streamed) == 40
    assert streamed == from_results
    # The history a late dashboard reads gives the same curves.
    assert sorted((s, x, y) for s, pts in c.curves(id).items() for x, y in pts) == from_results

    # Following a finished experiment yields its final state at once.
    again = list(c.progress(id, timeout=10))
    assert [e["state"] for e in again] == ["done"] and again[0]["done"] == 40


@pytest.mark.parametrize(
    "spec, code, needles",
    [
        ({"name": "a", "kind": "smoke", "trails": 5}, prehend_client.BadRequest, ["trails"]),
        ({"name": "a", "kind": "lunch"}, prehend_client.BadRequest, ["lunch"]),
        ('name = "a"\nkind = "smoke"\ntrails = 5\n', prehend_client.BadRequest, ["trails", "line 3"]),
        ('name = "a b"\nkind = "smoke"\n', prehend_client.BadRequest, ["a b"]),
        ({"name": "a", "kind": "smoke", "trials": 0}, prehend_client.BadRequest, ["trials = 0"]),
        ({"name": "a", "kind": "smoke", "version": 99}, prehend_client.UnsupportedVersion, ["99"]),
        ("lunch", prehend_client.NotFound, ["lunch", "smoke"]),
        ('{"name": ', prehend_client.BadRequest, ["JSON"]),
    ],
)
def test_malformed_submissions_raise_with_the_coordinators_message(system, spec, code, needles):
    with pytest.raises(code) as info:
        system.client.submit(spec)
    err = info.value
    assert err.code == code.code
    assert err.key == "prehend/experiments"
    for n in needles:
        assert n in err.message, f"{n!r} not in {err.message!r}"
    assert err.message in str(err)


def test_unknown_ids_models_and_policies_are_not_found(system):
    c = system.client
    with pytest.raises(prehend_client.NotFound, match="nope"):
        c.status("nope")
    with pytest.raises(prehend_client.NotFound, match="nope"):
        c.progress("nope")
    exp = c.submit({"name": "q", "kind": "null", "trials": 3})["id"]
    try:
        assert c.models(exp) == []
        assert c.policies(exp) == []
        # Every kind serves a report document; a null experiment's is its table of scores.
        doc = c.report(exp)
        assert doc["title"] == "Scores" and isinstance(doc["blocks"], list), doc
        with pytest.raises(prehend_client.NotFound) as info:
            c.model(exp, "q-table")
        assert "q-table" in info.value.message
        with pytest.raises(prehend_client.NotFound) as info:
            c.policy(exp, "grasp", {"state": [0, 1]})
        assert "grasp" in info.value.message and info.value.key == f"prehend/policies/{exp}/grasp"
    finally:
        c.cancel(exp)


def test_cancel_a_queued_experiment(system):
    c = system.client
    st = c.submit({"name": "to-cancel", "kind": "null", "trials": 100})
    assert st["state"] == "queued"
    st = c.cancel(st["id"])
    assert st["state"] == "cancelled"
    assert c.status(st["id"])["state"] == "cancelled"
    assert [e["state"] for e in c.progress(st["id"], timeout=10)] == ["cancelled"]


def test_workers_and_stats(system, workers):
    workers("w-stats")
    assert "w-stats" in system.client.workers()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        s = system.client.stats(timeout=3)
        if "w-stats" in s["workers"]:
            break
    assert "w-stats" in s["workers"]
    assert {"trials_per_s", "committed_total", "queued", "leased"} <= set(s)


def test_no_coordinator_gives_a_timeout_naming_key_and_endpoint(system):
    # A deployment prefix nobody serves: the GET gets no reply at all.
    with prehend_client.connect(system.endpoint, prefix="nobody", timeout=1.0) as c:
        with pytest.raises(prehend_client.NoReply) as info:
            c.experiments()
    msg = str(info.value)
    assert "nobody/experiments" in msg and system.endpoint in msg
    assert isinstance(info.value, TimeoutError)


def test_nothing_listening_gives_a_connect_error():
    from conftest import free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(prehend_client.ConnectError) as info:
        prehend_client.connect(ep)
    assert ep in str(info.value)


def curves_from_results(results):
    """The smoke kind's curve points rebuilt from its results (``settle_time_s/<shape>`` at x =
    item number), to check what the coordinator streams and serves against."""
    out = {}
    for item in results:
        smoke = (item.get("outcome") or {}).get("smoke") if isinstance(item.get("outcome"), dict) else None
        if isinstance(smoke, dict) and "settle_time_s" in smoke and item.get("seq") is not None:
            out.setdefault(f"settle_time_s/{smoke.get('shape', 'object')}", []).append(
                (float(item["item"]), float(smoke["settle_time_s"]))
            )
    for pts in out.values():
        pts.sort()
    return out
