"""The one error type the API answers with: an HTTP status and a one-line message."""

from __future__ import annotations


class RequestError(Exception):
    """A request the server will not serve: answered as `status` with {"error": message}."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = " ".join(message.split())
