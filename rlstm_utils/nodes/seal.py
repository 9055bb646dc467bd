"""The deployment's seal: every message and snapshot a member writes carries an HMAC under the deployment key.

Anyone who can reach the broker can publish on its subjects and write its object store; only a holder of
the deployment key can make a seal that verifies. Each member seals what it writes and checks what it
reads: a batch, an alert record, a progress or done mark, a node's snapshot (a pickle, unpickled only once
its seal verifies). What fails the check is refused with one line and counted, never acted on.

The seal is HMAC-SHA256 over the subject (or the snapshot's name), the headers that carry meaning
(``Nats-Msg-Id``, ``Rlstm-Batch-End``) and the payload, so a sealed message moved to another subject, or
given another batch boundary, fails. The key is 32 random bytes, given as 64 hex digits in
``RLSTM_DEPLOYMENT_KEY`` or in a file (``--key-file``, readable by its owner only); ``nodes local``
makes one per run. docs/scale.md has the threat model.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
from pathlib import Path

from ..core.errors import ConfigError

KEY_ENV = "RLSTM_DEPLOYMENT_KEY"
HEADER = "Rlstm-Seal"
SIGNED_HEADERS = ("Nats-Msg-Id", "Rlstm-Batch-End", "Rlstm-Block", "Rlstm-Layout", "Rlstm-Settings")
KEY_BYTES = 32
HOW = ('make one with python -c "import secrets; print(secrets.token_hex(32))" and give it to every member of '
       f"the deployment as {KEY_ENV} or in a file only its owner can read (--key-file)")


class SealError(ValueError):
    """A message or snapshot whose seal is missing or does not verify."""


class Seal:
    """Seals and checks under one deployment key."""

    def __init__(self, key: bytes):
        if len(key) < 16:
            raise ConfigError(f"the deployment key is {len(key)} bytes: at least 16 are needed; {HOW}")
        self._key = bytes(key)

    @classmethod
    def new(cls) -> Seal:
        return cls(secrets.token_bytes(KEY_BYTES))

    def hex(self) -> str:
        """The key as hex digits, for the environment of a member this process starts."""
        return self._key.hex()

    @classmethod
    def load(cls, key_file: Path | None = None) -> Seal:
        """The key from ``key_file``, else from ``RLSTM_DEPLOYMENT_KEY``; a ConfigError in one line if neither
        gives a usable one (or the file can be read by others)."""
        if key_file is not None:
            path = Path(key_file)
            try:
                mode = path.stat().st_mode
                text = path.read_text(encoding="ascii").strip()
            except (OSError, UnicodeDecodeError) as exc:
                raise ConfigError(f"--key-file {path}: cannot be read ({getattr(exc, 'strerror', None) or exc})"
                                  ) from None
            if mode & (stat.S_IRWXG | stat.S_IRWXO):
                raise ConfigError(f"--key-file {path}: readable by others (mode {stat.filemode(mode)}); "
                                  f"chmod 600 {path}")
            source = f"--key-file {path}"
        else:
            text = os.environ.get(KEY_ENV, "").strip()
            if not text:
                raise ConfigError(f"no deployment key: every member seals what it writes and checks what it "
                                  f"reads; {HOW}")
            source = KEY_ENV
        try:
            key = bytes.fromhex(text)
        except ValueError:
            raise ConfigError(f"{source}: not hex digits; {HOW}") from None
        return cls(key)

    def msg_id(self, base: str) -> str:
        """The broker's de-duplication id of a message named ``base`` (``<block>/<n>``, an alert's key, ...):
        ``base`` and a keyed tag, the same every time this deployment writes that message (so a repeat after a
        crash is still dropped), and one no intruder can take first to have the real message dropped."""
        tag = hmac.new(self._key, b"id\n" + base.encode(), hashlib.sha256).hexdigest()[:16]
        return f"{base}/{tag}"

    def _mac(self, name: str, data: bytes, headers: dict | None) -> str:
        h = hmac.new(self._key, digestmod=hashlib.sha256)
        h.update(name.encode() + b"\n")
        for k in SIGNED_HEADERS:
            h.update(f"{k}={(headers or {}).get(k, '')}\n".encode())
        h.update(data)
        return h.hexdigest()

    def headers(self, name: str, data: bytes, headers: dict | None = None) -> dict:
        """``headers`` with the seal of (``name``, ``data``, the signed ``headers``) added."""
        out = dict(headers or {})
        out[HEADER] = self._mac(name, data, out)
        return out

    def check(self, name: str, data: bytes, headers: dict | None) -> None:
        """A :class:`SealError` unless ``headers`` carry the seal of (``name``, ``data``, their signed headers)."""
        got = (headers or {}).get(HEADER)
        if isinstance(got, list):                   # object store metadata: lists of values
            got = got[0] if got else None
        if not got:
            raise SealError(f"{name}: no seal (not written by a member of this deployment)")
        flat = {k: (v[0] if isinstance(v, list) and v else v) for k, v in (headers or {}).items()}
        if not hmac.compare_digest(str(got), self._mac(name, data, flat)):
            raise SealError(f"{name}: the seal does not verify (written without this deployment's key, or altered)")


__all__ = ["HEADER", "KEY_ENV", "Seal", "SealError"]
