"""The errors a transport raises to its callers, the same for every implementation."""

from __future__ import annotations


class TransportError(Exception):
    """A request could not be carried out by the transport."""


class RequestTimeout(TransportError):
    """No reply arrived within the request's timeout."""


class NoResponder(TransportError):
    """The query finished without any reply: nobody serves that key."""
