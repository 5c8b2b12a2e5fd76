"""API keys: read only from the environment, and kept out of logs and error messages.

Config objects store the *name* of the environment variable, never its value. The value is read
at client construction and handed straight to the SDK. As a second line of defence, a logging
filter masks every key value read through :func:`read_api_key`, plus anything shaped like a
bearer token, in the loggers this layer and its SDKs use.
"""

from __future__ import annotations

import logging
import os
import re
import threading
from collections.abc import Iterable

__all__ = ["REDACTED", "RedactingFilter", "install_redacting_filter", "read_api_key", "redact"]

REDACTED = "***"

# Key-shaped substrings: OpenAI-style "sk-..." and any Authorization bearer value.
_KEY_PATTERNS = (
    re.compile(r"sk-[A-Za-z0-9_\-]{6,}"),
    re.compile(r"(?i)(bearer\s+)[A-Za-z0-9._~+/\-]+=*"),
)
# Loggers that see requests: ours and the HTTP stack below the openai SDK (which newer SDKs
# ship as httpx2/httpcore2).
DEFAULT_LOGGERS = (
    "llm_assist", "llm_assist.llm", "llm_assist.llm.client", "llm_assist.llm.openai_client",
    "llm_assist.llm.cache", "llm_assist.llm.llamacpp_models", "openai", "openai._base_client",
    "httpx", "httpx2", "httpcore", "httpcore.http11", "httpcore.connection", "httpcore2",
    "httpcore2.http11", "httpcore2.connection",
)
_LOGGER_PREFIXES = ("llm_assist", "openai", "httpx", "httpcore")

_known_secrets: set[str] = set()
_lock = threading.Lock()


def read_api_key(env_var: str | None) -> str | None:
    """Return the value of ``env_var`` (``None`` if unset or empty) and register it for masking.

    Args:
        env_var: Name of the environment variable, or ``None`` for "no key".
    """
    if not env_var:
        return None
    value = os.environ.get(env_var, "").strip()
    if not value:
        return None
    with _lock:
        _known_secrets.add(value)
    return value


def redact(text: str) -> str:
    """Mask every registered key and every key-shaped substring of ``text``."""
    with _lock:
        secrets = sorted(_known_secrets, key=len, reverse=True)
    for secret in secrets:
        text = text.replace(secret, REDACTED)
    text = _KEY_PATTERNS[0].sub(REDACTED, text)
    return _KEY_PATTERNS[1].sub(lambda m: m.group(1) + REDACTED, text)


class RedactingFilter(logging.Filter):
    """A logging filter that rewrites records with :func:`redact` (it never drops records)."""

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            message = record.getMessage()
        except Exception:  # a malformed record is the logging module's problem, not ours
            return True
        cleaned = redact(message)
        if cleaned != message:
            record.msg, record.args = cleaned, None
        return True


_filter = RedactingFilter()


def install_redacting_filter(logger_names: Iterable[str] = DEFAULT_LOGGERS) -> None:
    """Attach the shared :class:`RedactingFilter` to the named loggers (idempotent).

    A logger filter only sees records created on that logger (not on its children), so besides
    the explicit names every already-created logger under those packages gets the filter too.
    """
    existing = [n for n in logging.root.manager.loggerDict if n.startswith(_LOGGER_PREFIXES)]
    for name in {*logger_names, *existing}:
        logger = logging.getLogger(name)
        if _filter not in logger.filters:
            logger.addFilter(_filter)
