"""A small Python client of Prehend's public JSON API over eclipse-zenoh.

>>> import prehend_client
>>> with prehend_client.connect("tcp/127.0.0.1:7447") as c:
...     st = c.submit("smoke")
...     for ev in c.progress(st["id"]):
...         print(ev["done"], "/", ev["total"])
"""

from .client import DEFAULT_ENDPOINT, FINAL_STATES, Client, connect
from .errors import (
    BadRequest,
    Conflict,
    ConnectError,
    InternalError,
    NoReply,
    NotFound,
    PrehendError,
    Unavailable,
    UnsupportedVersion,
)

__all__ = [
    "DEFAULT_ENDPOINT",
    "FINAL_STATES",
    "Client",
    "connect",
    "PrehendError",
    "BadRequest",
    "UnsupportedVersion",
    "NotFound",
    "Conflict",
    "Unavailable",
    "InternalError",
    "NoReply",
    "ConnectError",
]
