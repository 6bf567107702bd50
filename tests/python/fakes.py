"""Test doubles shared by the tests of tests/python."""

import grpc


class FakeRpcError(grpc.RpcError, grpc.Call):
    """What grpc raises: an RpcError that is also the Call."""

    def __init__(self, code, details="", trailing=()):
        self._code, self._details, self._trailing = code, details, tuple(trailing)

    def code(self):
        return self._code

    def details(self):
        return self._details

    def trailing_metadata(self):
        return self._trailing

    def initial_metadata(self):
        return ()

    def is_active(self):
        return False

    def time_remaining(self):
        return None

    def cancel(self):
        return False

    def add_callback(self, callback):
        return False


class BrokenStream:
    """A real server stream that the "network" loses after `after` messages:
    then it raises UNAVAILABLE without a detail, as a dropped connection does."""

    def __init__(self, call, after):
        self._call, self._left = call, after

    def __iter__(self):
        return self

    def __next__(self):
        if self._left <= 0:
            self._call.cancel()
            raise FakeRpcError(grpc.StatusCode.UNAVAILABLE, "simulated: connection lost")
        self._left -= 1
        return next(self._call)

    def cancel(self):
        return self._call.cancel()


class BreakFirstStreams:
    """Stands in for a stub method: its first `streams` calls are broken
    after `after` messages, the rest pass; `requests` records every request."""

    def __init__(self, method, after, streams=1):
        self._method, self._after, self._streams = method, after, streams
        self.requests = []

    def __call__(self, request, **kwargs):
        self.requests.append(request)
        call = self._method(request, **kwargs)
        if len(self.requests) <= self._streams:
            return BrokenStream(call, self._after)
        return call
