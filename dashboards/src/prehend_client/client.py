"""The Prehend client: a Zenoh session plus the public API's keys, in JSON."""

from __future__ import annotations

import json
import os
import queue
import re
import time
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, Iterator, List, Optional, Tuple, Union

import zenoh

from .errors import ConnectError, NoReply, NotFound, PrehendError, from_error_reply

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
FINAL_STATES = frozenset({"done", "failed", "cancelled"})
# A key segment Prehend accepts as a name: built-in experiments, worker names.
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,128}$")

Spec = Union[Dict[str, Any], str, Path]


def _endpoints(endpoints: Union[None, str, Iterable[str]]) -> List[str]:
    if endpoints is None:
        env = os.environ.get("PREHEND_CONNECT")
        endpoints = env.split(",") if env else [DEFAULT_ENDPOINT]
    if isinstance(endpoints, str):
        endpoints = [endpoints]
    return [e.strip() for e in endpoints if e and e.strip()]


class Client:
    """A connection to a Prehend deployment.

    ``endpoints``: Zenoh locators to connect to (a coordinator's ``--listen`` endpoint, or a
    zenohd router). ``mode``: the Zenoh session mode, ``client`` by default (it needs no
    scouting and works both against a peer coordinator and a router). ``timeout``: seconds to
    wait for a reply to each GET. ``config``: a ``zenoh.Config``, or the path of a zenoh json5
    file (such as the client role's ``client.json5`` of a secured deployment, deploy/secure/),
    to use instead; mode, TLS and scouting are then taken from it, and ``endpoints``, when
    given, replace its connect endpoints.
    """

    def __init__(
        self,
        endpoints: Union[None, str, Iterable[str]] = None,
        *,
        prefix: str = "prehend",
        timeout: float = 5.0,
        mode: str = "client",
        config: Union[None, str, Path, "zenoh.Config"] = None,
    ):
        explicit = endpoints is not None
        self.endpoints = _endpoints(endpoints)
        self.prefix = prefix.rstrip("/")
        self.timeout = float(timeout)
        if config is None:
            config = zenoh.Config()
            config.insert_json5("mode", json.dumps(mode))
            config.insert_json5("connect/endpoints", json.dumps(self.endpoints))
            config.insert_json5("scouting/multicast/enabled", "false")
        else:
            if isinstance(config, (str, Path)):
                try:
                    config = zenoh.Config.from_file(str(config))
                except Exception as e:
                    raise ConnectError(f"zenoh config {config}: {e}") from None
            if explicit:
                config.insert_json5("connect/endpoints", json.dumps(self.endpoints))
            else:
                try:
                    self.endpoints = list(json.loads(config.get_json("connect/endpoints")))
                except Exception:
                    self.endpoints = ["(the config's endpoints)"]
        try:
            self.session = zenoh.open(config)
        except Exception as e:  # zenoh raises ZError with the transport's explanation
            raise ConnectError(
                f"cannot open a Zenoh session to {', '.join(self.endpoints)}: {e}; "
                "is a coordinator (prehend up --serve / prehend coordinator) or router listening there?"
            ) from None
        self._closed = False

    # -- plumbing -------------------------------------------------------------------------

    def key(self, *segments: str) -> str:
        return "/".join([self.prefix, *segments])

    def get(self, key: str, payload: Optional[Union[str, bytes]] = None, timeout: Optional[float] = None) -> Any:
        """One GET on ``key``; returns the decoded JSON reply, raises on an error reply or none."""
        t = self.timeout if timeout is None else float(timeout)
        kwargs: Dict[str, Any] = {"timeout": t}
        if payload is not None:
            kwargs["payload"] = payload.encode() if isinstance(payload, str) else payload
        for reply in self.session.get(key, **kwargs):
            if reply.ok is not None:
                text = reply.ok.payload.to_bytes()
                try:
                    return json.loads(text)
                except ValueError:
                    raise PrehendError(
                        f"undecodable reply: {text[:200]!r}", key=key, code="bad_reply"
                    ) from None
            raise from_error_reply(reply.err.payload.to_bytes(), key=key)
        raise NoReply(
            f"no coordinator answered on {key} within {t:g} s "
            f"(connected to {', '.join(self.endpoints) or 'the configured endpoints'}); "
            "is a coordinator running with this prefix?",
            key=key,
        )

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self.session.close()
            except Exception:
                pass

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- experiments ----------------------------------------------------------------------

    def experiments(self) -> List[Dict[str, Any]]:
        """Every experiment's Status."""
        return self.get(self.key("experiments"))

    def status(self, id: str) -> Dict[str, Any]:
        return self.get(self.key("experiments", id))

    def submit(self, spec: Spec) -> Dict[str, Any]:
        """Submits an experiment; returns its Status (``["id"]`` is the new id).

        ``spec`` is a dict (``{"name", "kind", "seed", "trials"}``), TOML text, a path to a
        TOML file, a JSON string, or the name of a built-in experiment (``smoke``, ``null``).
        """
        if isinstance(spec, Path):
            body = spec.read_text()
        elif isinstance(spec, dict):
            body = json.dumps(spec)
        elif isinstance(spec, str):
            if _NAME.match(spec.strip()) and "=" not in spec:
                body = json.dumps({"builtin": spec.strip()})
            else:
                body = spec
        else:
            raise TypeError(f"spec must be a dict, TOML/JSON text, a Path or a built-in name, not {type(spec).__name__}")
        return self.get(self.key("experiments"), payload=body)

    def cancel(self, id: str) -> Dict[str, Any]:
        return self.get(self.key("experiments", id, "cancel"))

    def results(self, id: str, page_size: int = 1000) -> List[Dict[str, Any]]:
        """Every item of the experiment: {item, phase, attempts, state, seq, worker, outcome, error},
        read page by page (see :meth:`results_pages`)."""
        return [item for page in self.results_pages(id, page_size) for item in page]

    def results_pages(self, id: str, page_size: int = 1000) -> Iterator[List[Dict[str, Any]]]:
        """The experiment's items a page at a time (``…/results?from=<item>;limit=<n>``), so that
        a client of a long experiment never asks for all of it in one reply."""
        start = 0
        while True:
            page = self.get(f"{self.key('experiments', id, 'results')}?from={start};limit={page_size}")
            if not page:
                return
            if page[0]["item"] != start:
                raise PrehendError(
                    f"asked for items from {start}, got items from {page[0]['item']}: "
                    "this coordinator does not page results (an older version?)",
                    key=self.key("experiments", id, "results"),
                    code="bad_reply",
                )
            yield page
            start = page[-1]["item"] + 1

    def wait(self, id: str, timeout: Optional[float] = None) -> Dict[str, Any]:
        """Follows progress until the experiment ends; returns its final Status."""
        for _ in self.progress(id, timeout=timeout):
            pass
        return self.status(id)

    def progress(self, id: str, timeout: Optional[float] = None, poll: float = 2.0) -> "ProgressStream":
        """Live ProgressEvents of one experiment, as an iterator that ends after the event with
        a final state (done, failed, cancelled).

        The subscription is made by this call, before it returns, so no event published after
        the call is missed. The status is read at once too: an unknown id raises NotFound
        here, and an experiment that is already over yields one event built from its status.
        When no event arrives for ``poll`` seconds the status is read again, so a missed final
        event cannot hang the iterator. ``timeout``: overall seconds before :class:`NoReply`.
        Use it as a context manager (or call ``close()``) to stop early.
        """
        return ProgressStream(self, id, timeout, poll)

    def subscribe_progress(self, callback: Callable[[Dict[str, Any]], None], id: str = "*") -> Any:
        """Calls ``callback(event)`` for every progress event (of every experiment by default).

        Returns the Zenoh subscriber; keep it (and call ``undeclare()`` to stop)."""
        return self._subscribe_json(self.key("experiments", id, "progress"), callback)

    def subscribe_stats(self, callback: Callable[[Dict[str, Any]], None]) -> Any:
        """Calls ``callback(stats)`` for every ``prehend/stats`` publication (about 1/s)."""
        return self._subscribe_json(self.key("stats"), callback)

    def _subscribe_json(self, key: str, callback: Callable[[Dict[str, Any]], None]) -> Any:
        def on_sample(sample: "zenoh.Sample") -> None:
            try:
                value = json.loads(sample.payload.to_bytes())
            except ValueError:
                return
            callback(value)

        return self.session.declare_subscriber(key, on_sample)

    def stats(self, timeout: float = 3.0) -> Dict[str, Any]:
        """The next ``prehend/stats`` publication: {trials_per_s, committed_total, queued, leased, workers}."""
        q: "queue.Queue[Dict[str, Any]]" = queue.Queue()
        sub = self.subscribe_stats(q.put)
        try:
            return q.get(timeout=timeout)
        except queue.Empty:
            raise NoReply(
                f"no stats published on {self.key('stats')} within {timeout:g} s "
                f"(connected to {', '.join(self.endpoints)})",
                key=self.key("stats"),
            ) from None
        finally:
            sub.undeclare()

    def workers(self, timeout: float = 2.0) -> List[str]:
        """Names of the live workers, from their liveliness tokens ``prehend/workers/<name>``."""
        names = []
        for reply in self.session.liveliness().get(self.key("workers", "*"), timeout=timeout):
            if reply.ok is not None:
                name = str(reply.ok.key_expr).rsplit("/", 1)[-1]
                # A token on a wildcard key names no worker (it overlaps all of them).
                if _NAME.match(name):
                    names.append(name)
        return sorted(set(names))

    def subscribe_workers(self, on_change: Callable[[str, bool], None]) -> Any:
        """Calls ``on_change(name, alive)`` as worker liveliness tokens appear and vanish
        (with the tokens alive now replayed first)."""

        def on_sample(sample: "zenoh.Sample") -> None:
            name = str(sample.key_expr).rsplit("/", 1)[-1]
            if _NAME.match(name):
                on_change(name, sample.kind == zenoh.SampleKind.PUT)

        return self.session.liveliness().declare_subscriber(
            self.key("workers", "*"), on_sample, history=True
        )

    # -- models and policies --------------------------------------------------------------

    def models(self, id: str) -> List[str]:
        """Names of the models the experiment serves."""
        return self.get(self.key("models", id))

    def model(self, id: str, name: str) -> Dict[str, Any]:
        """A model snapshot {experiment, model, version, log_position, body}; ``body`` is the
        model's JSON text, and ``value`` is that text decoded (``None`` if it is not JSON)."""
        snap = self.get(self.key("models", id, name))
        body = snap.get("body") if isinstance(snap, dict) else None
        if isinstance(body, str):
            try:
                snap["value"] = json.loads(body)
            except ValueError:
                snap["value"] = None
        return snap

    def policies(self, id: str) -> List[str]:
        """Names of the policies the experiment serves (listed from the same declaration that
        serves them)."""
        return self.get(self.key("policies", id))

    def report(self, id: str) -> Dict[str, Any]:
        """The experiment's report document: {title, summary, blocks} of headings, Markdown
        text, tables and figures (docs/protocol.md, "Reports")."""
        return self.get(self.key("experiments", id, "report"))

    def policy(self, id: str, name: str, query: Any = None) -> Any:
        """Asks a learned policy: ``query`` (any JSON value) in, the decoded JSON answer out."""
        payload = json.dumps({} if query is None else query)
        return self.get(self.key("policies", id, name), payload=payload)

    # -- curves ---------------------------------------------------------------------------

    def curves(self, id: str) -> Dict[str, List[Tuple[float, float]]]:
        """The experiment's curve points so far, as {series: [(x, y), ...]} sorted by x: every
        distinct point, or for a series of more than 2,048 an even subsample of them (real
        points; the full series is in :meth:`results`).

        Progress events carry only the points added since the previous event, so a client
        that joins late asks for the history, ``<prefix>/experiments/<id>/curves``: the
        coordinator serves it, and nothing is rebuilt here from the results.
        """
        raw = self.get(self.key("experiments", id, "curves"))
        out: Dict[str, List[Tuple[float, float]]] = {}
        points = raw.get("points", raw) if isinstance(raw, dict) else raw
        if isinstance(points, dict):  # {series: [[x, y], ...]}
            for series, pts in points.items():
                out[series] = sorted((float(x), float(y)) for x, y in pts)
        else:  # [{series, x, y}, ...]
            for p in points:
                out.setdefault(p["series"], []).append((float(p["x"]), float(p["y"])))
            for pts in out.values():
                pts.sort()
        return out


class ProgressStream:
    """The iterator returned by :meth:`Client.progress`."""

    def __init__(self, client: Client, id: str, timeout: Optional[float], poll: float):
        self.client = client
        self.id = id
        self.timeout = timeout
        self.poll = poll
        self.key = client.key("experiments", id, "progress")
        self._q: "queue.Queue[Dict[str, Any]]" = queue.Queue()
        self._done = False
        self._sub = client._subscribe_json(self.key, self._q.put)
        self._deadline = None if timeout is None else time.monotonic() + timeout
        try:
            st = client.status(id)
        except BaseException:
            self.close()
            raise
        self._pending_final = _event_from_status(st) if st["state"] in FINAL_STATES else None

    def __iter__(self) -> "ProgressStream":
        return self

    def __next__(self) -> Dict[str, Any]:
        if self._done:
            raise StopIteration
        if self._pending_final is not None:
            return self._finish(self._pending_final)
        while True:
            wait = self.poll
            if self._deadline is not None:
                wait = min(wait, self._deadline - time.monotonic())
                if wait <= 0:
                    self.close()
                    raise NoReply(f"experiment {self.id} did not end within {self.timeout:g} s", key=self.key)
            try:
                ev = self._q.get(timeout=wait)
            except queue.Empty:
                st = self.client.status(self.id)
                if st["state"] in FINAL_STATES:
                    return self._finish(_event_from_status(st))
                continue
            if ev.get("state") in FINAL_STATES:
                return self._finish(ev)
            return ev

    def _finish(self, ev: Dict[str, Any]) -> Dict[str, Any]:
        self.close()
        return ev

    def close(self) -> None:
        if not self._done:
            self._done = True
            try:
                self._sub.undeclare()
            except Exception:
                pass

    def __enter__(self) -> "ProgressStream":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _event_from_status(st: Dict[str, Any]) -> Dict[str, Any]:
    return {
        "id": st["id"],
        "state": st["state"],
        "phase": st.get("phase", ""),
        "done": st.get("done", 0),
        "total": st.get("total", 0),
        "failed": st.get("failed", 0),
        "elapsed_s": st.get("elapsed_s", 0.0),
        "log_position": st.get("done", 0),
        "scores": st.get("scores", {}),
        "points": [],
    }


def connect(endpoints: Union[None, str, Iterable[str]] = None, **kwargs: Any) -> Client:
    """Opens a client on ``endpoints`` (default: ``$PREHEND_CONNECT`` or tcp/127.0.0.1:7447)."""
    return Client(endpoints, **kwargs)
