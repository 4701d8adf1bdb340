"""Secrets out of the access log: a token that must travel in a URL (a first link to the label
page, a client that cannot keep the session cookie) is logged as `token=***`.

A query parameter is masked when its name, percent-decoded as the server decodes it, holds
`token` in any case: the server takes `?tok%65n=` as `?token=`, so the log must not print it in
clear either."""

from __future__ import annotations

import logging
import re
from urllib.parse import unquote_plus

_PARAM = re.compile(r"([?&])([^=&\s\"]*)=([^&\s\"]*)")


def _mask(m: re.Match) -> str:
    if "token" in unquote_plus(m.group(2)).casefold():
        return f"{m.group(1)}{m.group(2)}=***"
    return m.group(0)


def scrub(text: str) -> str:
    return _PARAM.sub(_mask, text)


class ScrubSecrets(logging.Filter):
    """Rewrites a record's message and arguments (uvicorn's access log passes the path with its
    query string as an argument) before any handler formats it."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = scrub(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(scrub(a) if isinstance(a, str) else a for a in record.args)
        return True


def install(logger_name: str = "uvicorn.access") -> None:
    logger = logging.getLogger(logger_name)
    if not any(isinstance(f, ScrubSecrets) for f in logger.filters):
        logger.addFilter(ScrubSecrets())
