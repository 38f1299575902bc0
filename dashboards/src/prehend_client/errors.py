"""Exceptions raised by the Prehend client.

Every error reply of the coordinator is a Zenoh error reply whose payload is JSON
``{"error": "<code>", "message": "..."}``; each code maps to one subclass of
:class:`PrehendError`, which carries the coordinator's message unchanged.
"""

from __future__ import annotations

import json
from typing import Optional


class PrehendError(Exception):
    """Base class of every error the client raises.

    ``code`` is the coordinator's machine-readable code (``bad_request``, ``not_found``, ...),
    ``message`` its human-readable explanation, and ``key`` the key expression that was asked.
    """

    code = "error"

    def __init__(self, message: str, key: Optional[str] = None, code: Optional[str] = None):
        self.message = message
        self.key = key
        if code is not None:
            self.code = code
        super().__init__(f"{self.code}: {message}" + (f" (on {key})" if key else ""))


class BadRequest(PrehendError):
    code = "bad_request"


class UnsupportedVersion(PrehendError):
    code = "unsupported_version"


class NotFound(PrehendError):
    code = "not_found"


class Conflict(PrehendError):
    code = "conflict"


class Unavailable(PrehendError):
    code = "unavailable"


class InternalError(PrehendError):
    code = "internal"


class NoReply(PrehendError, TimeoutError):
    """No coordinator answered within the timeout (a Zenoh GET with no queryable gets no reply)."""

    code = "no_reply"


class ConnectError(PrehendError, ConnectionError):
    """The Zenoh session could not be opened (for example, nothing listens on the endpoint)."""

    code = "connect"


_BY_CODE = {
    cls.code: cls
    for cls in (BadRequest, UnsupportedVersion, NotFound, Conflict, Unavailable, InternalError)
}


def from_error_reply(payload: bytes, key: Optional[str] = None) -> PrehendError:
    """Turns the payload of a Zenoh error reply into the matching exception."""
    text = payload.decode("utf-8", errors="replace")
    try:
        body = json.loads(text)
    except ValueError:
        body = None
    if isinstance(body, dict) and isinstance(body.get("error"), str):
        code = body["error"]
        message = str(body.get("message", ""))
        cls = _BY_CODE.get(code, PrehendError)
        return cls(message, key=key, code=code)
    return PrehendError(text or "error reply without a payload", key=key, code="error")
