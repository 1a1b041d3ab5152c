"""Connecting to a coordinator: the URL, TLS and the bearer token, in one place.

Both :class:`flapfarm.Client` and :class:`flapfarm.Worker` dial a coordinator the way
the Rust worker does: ``http://HOST:PORT`` in clear (loopback, tests), ``https://HOST:PORT``
over TLS, trusting the system roots or the CA certificate given with ``tls_ca``. A token
(a role token from ``deploy/gen-secrets.sh``) is sent on every call as
``authorization: Bearer <token>``; it comes from the ``token`` argument, else the file
``token_file``, else ``$FLAPFARM_TOKEN``, never from a command line.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Sequence, Tuple, Union
from urllib.parse import urlparse

import grpc

__all__ = ["connect", "resolve_token"]

PathLike = Union[str, "os.PathLike[str]"]

#: Largest message sent or received, matching the coordinator's default limit (16 MiB).
MAX_MESSAGE_BYTES = 16 * 1024 * 1024


def resolve_token(token: Optional[str], token_file: Optional[PathLike]) -> Optional[str]:
    """The bearer token to send: ``token``, else the contents of ``token_file``, else
    ``$FLAPFARM_TOKEN``, else none."""
    if token:
        return token.strip()
    if token_file is not None:
        text = Path(token_file).read_text().strip()
        if not text:
            raise ValueError(f"the token file {token_file} is empty")
        return text
    env = os.environ.get("FLAPFARM_TOKEN", "").strip()
    return env or None


def _target(url: str) -> Tuple[str, bool]:
    """The ``host:port`` of ``url`` and whether it asks for TLS."""
    parsed = urlparse(url if "://" in url else f"http://{url}")
    if parsed.scheme not in ("http", "https"):
        raise ValueError(f"coordinator URL {url!r}: the scheme must be http or https")
    if not parsed.hostname or parsed.port is None:
        raise ValueError(f"coordinator URL {url!r} must name a host and a port")
    host = parsed.hostname
    if ":" in host:  # an IPv6 literal
        host = f"[{host}]"
    return f"{host}:{parsed.port}", parsed.scheme == "https"


class _BearerToken(grpc.AuthMetadataPlugin):
    def __init__(self, token: str) -> None:
        self._metadata = (("authorization", f"Bearer {token}"),)

    def __call__(self, context, callback) -> None:  # noqa: ANN001 (grpc's signature)
        callback(self._metadata, None)


def _token_metadata(token: Optional[str]) -> Sequence[Tuple[str, str]]:
    return (("authorization", f"Bearer {token}"),) if token else ()


def connect(
    url: str,
    *,
    token: Optional[str] = None,
    tls_ca: Optional[PathLike] = None,
) -> Tuple[grpc.Channel, Sequence[Tuple[str, str]]]:
    """A channel to the coordinator at ``url`` and the metadata to send on each call.

    Over TLS the token travels as call credentials; in clear (only sensible on loopback)
    it is returned as metadata for the caller to attach.
    """
    target, tls = _target(url)
    options = [
        ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
        ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
    ]
    if tls_ca is not None and not tls:
        raise ValueError(f"tls_ca was given but the coordinator URL {url!r} is not https")
    if not tls:
        return grpc.insecure_channel(target, options=options), _token_metadata(token)
    roots = Path(tls_ca).read_bytes() if tls_ca is not None else None
    creds = grpc.ssl_channel_credentials(root_certificates=roots)
    if token:
        creds = grpc.composite_channel_credentials(
            creds, grpc.metadata_call_credentials(_BearerToken(token))
        )
    return grpc.secure_channel(target, creds, options=options), ()
