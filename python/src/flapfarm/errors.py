"""The one exception type of the package: a failed call to the coordinator.

Every gRPC failure is raised as a :class:`FlapfarmError` that carries the status code
and the server's message, so a caller can branch on ``err.code`` (e.g.
``grpc.StatusCode.INVALID_ARGUMENT`` for a bad campaign config, ``NOT_FOUND`` for an
unknown campaign) and show ``err.message`` to a person as it is.
"""

from __future__ import annotations

from typing import Optional

import grpc

__all__ = ["FlapfarmError"]


class FlapfarmError(Exception):
    """A call to the coordinator failed.

    Attributes:
        code: the gRPC status code (``grpc.StatusCode``).
        message: the server's message (for ``INVALID_ARGUMENT`` it names the field).
        call: what was being done, e.g. ``"SubmitCampaign"``.
    """

    def __init__(self, code: grpc.StatusCode, message: str, call: str = "") -> None:
        self.code = code
        self.message = message
        self.call = call
        where = f"{call}: " if call else ""
        super().__init__(f"{where}{code.name}: {message}")

    @classmethod
    def from_rpc(cls, err: grpc.RpcError, call: str = "") -> "FlapfarmError":
        """The error for a failed gRPC call ``err``."""
        code: Optional[grpc.StatusCode] = None
        message = str(err)
        if isinstance(err, grpc.Call):
            code = err.code()
            message = err.details() or ""
        return cls(code or grpc.StatusCode.UNKNOWN, message, call)
