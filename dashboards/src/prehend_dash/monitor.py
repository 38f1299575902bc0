"""A thread-safe in-process picture of a Prehend deployment, fed by Zenoh.

Zenoh callbacks (progress events, stats, worker liveliness) and one refresher thread (the
experiment list, curve history of experiments first seen, results of the watched experiment)
write into it; the web app's callbacks read consistent copies under one lock.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any, Dict, List, Optional, Tuple

from prehend_client import FINAL_STATES, Client, PrehendError

from .analysis import outcome_counts


class Monitor:
    def __init__(self, client: Client, refresh_s: float = 2.0, stats_history: int = 300):
        self.client = client
        self.refresh_s = refresh_s
        self._lock = threading.Lock()
        self.experiments: Dict[str, Dict[str, Any]] = {}
        self.curves: Dict[str, Dict[str, Dict[Tuple[float, float], None]]] = {}
        self.outcomes: Dict[str, Dict[str, int]] = {}
        self._outcomes_final: set = set()
        self._outcomes_read: Dict[str, Tuple[float, Any]] = {}
        self.results_every_s = 4.0
        self._backfilled: set = set()
        self.stats: deque = deque(maxlen=stats_history)
        self.workers: Dict[str, bool] = {}
        self.events = 0
        self.error: Optional[str] = None
        self.watched: Optional[str] = None
        self._stop = threading.Event()
        self._subs: List[Any] = []
        self._thread: Optional[threading.Thread] = None

    # -- feeding --------------------------------------------------------------------------

    def start(self) -> "Monitor":
        self._subs.append(self.client.subscribe_progress(self._on_progress))
        self._subs.append(self.client.subscribe_stats(self._on_stats))
        self._subs.append(self.client.subscribe_workers(self._on_worker))
        self._thread = threading.Thread(target=self._loop, name="prehend-monitor", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass

    def _on_progress(self, ev: Dict[str, Any]) -> None:
        id = ev.get("id")
        if not isinstance(id, str):
            return
        with self._lock:
            self.events += 1
            st = self.experiments.setdefault(id, {"id": id, "name": id, "kind": "?"})
            for k in ("state", "phase", "done", "total", "failed", "elapsed_s", "scores"):
                if k in ev:
                    st[k] = ev[k]
            curves = self.curves.setdefault(id, {})
            for p in ev.get("points") or []:
                try:
                    # Keyed by (x, y), not x: several runs of one experiment may publish the
                    # same x on one series (episode k of each run); the backfill and the live
                    # stream may overlap, and give the very same (x, y) then.
                    curves.setdefault(p["series"], {})[(float(p["x"]), float(p["y"]))] = None
                except (KeyError, TypeError, ValueError):
                    continue

    def _on_stats(self, s: Dict[str, Any]) -> None:
        with self._lock:
            self.stats.append((time.time(), s))

    def _on_worker(self, name: str, alive: bool) -> None:
        with self._lock:
            if alive:
                self.workers[name] = True
            else:
                self.workers.pop(name, None)

    def _loop(self) -> None:
        while True:
            self.refresh()
            if self._stop.wait(self.refresh_s):
                return

    def refresh(self) -> None:
        """Reads the experiment list, and for the watched experiment its curve history (once)
        and its outcome distribution. Errors are kept for the page, never raised."""
        try:
            listing = self.client.experiments()
        except PrehendError as e:
            with self._lock:
                self.error = str(e)
            return
        with self._lock:
            self.error = None
            fresh: Dict[str, Dict[str, Any]] = {}
            for st in listing:
                cur = self.experiments.get(st["id"], {})
                # A progress event may be newer than the listing: keep the larger count.
                if cur.get("done", -1) > st.get("done", 0) and st["state"] not in FINAL_STATES:
                    st = {**st, **{k: cur[k] for k in ("done", "failed", "elapsed_s", "scores") if k in cur}}
                fresh[st["id"]] = {**cur, **st}
            # The listing is the whole truth: drop what it no longer has (a coordinator
            # restarted on another store), with its curves and outcomes.
            for gone in set(self.experiments) - set(fresh):
                self.curves.pop(gone, None)
                self.outcomes.pop(gone, None)
                self._backfilled.discard(gone)
                self._outcomes_final.discard(gone)
                self._outcomes_read.pop(gone, None)
            self.experiments = fresh
        # Curve history and outcomes only for the experiment on the page (cheap with many).
        watched = self.watched or self.default_experiment()
        if watched:
            if watched not in self._backfilled:
                self._backfill(watched)
            self._refresh_outcomes(watched)

    def _backfill(self, id: str) -> None:
        try:
            history = self.client.curves(id)
        except PrehendError:
            return
        with self._lock:
            curves = self.curves.setdefault(id, {})
            for series, pts in history.items():
                c = curves.setdefault(series, {})
                for x, y in pts:
                    c[(float(x), float(y))] = None
            self._backfilled.add(id)

    def _refresh_outcomes(self, id: str) -> None:
        """Re-reads the results (they can be large) only when the count of committed trials
        moved, and at most every ``results_every_s`` while the experiment runs."""
        if id in self._outcomes_final:
            return
        with self._lock:
            st = self.experiments.get(id, {})
            # Only results read after the state was final are final.
            final = st.get("state") in FINAL_STATES
            done = st.get("done")
        last = self._outcomes_read.get(id)
        now = time.monotonic()
        if last is not None and not final and (last[1] == done or now - last[0] < self.results_every_s):
            return
        self._outcomes_read[id] = (now, done)
        try:
            results = self.client.results(id)
        except PrehendError:
            return
        counts = outcome_counts(results)
        with self._lock:
            self.outcomes[id] = counts
            if final:
                self._outcomes_final.add(id)

    # -- reading --------------------------------------------------------------------------

    def default_experiment(self) -> Optional[str]:
        """The experiment to show when none is chosen: the latest running, else the latest."""
        with self._lock:
            exps = list(self.experiments.values())
        if not exps:
            return None
        running = [e for e in exps if e.get("state") == "running"]
        pool = running or exps
        return max(pool, key=lambda e: _id_order(e["id"]))["id"]

    def snapshot(self, id: Optional[str]) -> Dict[str, Any]:
        with self._lock:
            exps = sorted(self.experiments.values(), key=lambda e: _id_order(e["id"]), reverse=True)
            return {
                "experiments": [dict(e) for e in exps],
                "experiment": dict(self.experiments.get(id, {})) if id else None,
                "curves": {
                    s: sorted(pts) for s, pts in self.curves.get(id, {}).items()
                }
                if id
                else {},
                "outcomes": dict(self.outcomes.get(id, {})) if id else {},
                "stats": list(self.stats),
                "workers": sorted(self.workers),
                "events": self.events,
                "error": self.error,
            }


def _id_order(id: str) -> Tuple[int, str]:
    """Ids look like ``<name>-<n>``: order by n, then by text."""
    tail = id.rsplit("-", 1)[-1]
    return (int(tail) if tail.isdigit() else -1, id)
