"""The error model (protocol/SPEC.md "Errors"): one exception, PmdError.

A failed call ends with a gRPC status code; when pmdd has more to say, the
trailer `grpc-status-details-bin` holds a pmd.v1.RpcStatus (the wire twin of
google.rpc.Status) whose details pack one pmd.v1.ErrorDetail: the fault of
docs/errors.md (code, name), the field to blame, why, and what the operator
does about it. A status without that detail (a transport error, a proxy,
DEADLINE_EXCEEDED) is still an error; its fault fields are then empty.
"""

import grpc
from google.protobuf.message import DecodeError

from pmd.v1 import errors_pb2

DETAILS_KEY = "grpc-status-details-bin"
_DETAIL_TYPE = "pmd.v1.ErrorDetail"


def decode_status_details(raw):
    """The ErrorDetail inside a `grpc-status-details-bin` value, or None.

    Any's type URL names its type by what follows the last "/" (the prefix
    is anybody's); details of other types are skipped, and bytes that do not
    parse give None rather than an exception: the detail is optional."""
    if not raw:
        return None
    try:
        status = errors_pb2.RpcStatus.FromString(bytes(raw))
        for any_ in status.details:
            if any_.type_url.rsplit("/", 1)[-1] == _DETAIL_TYPE:
                return errors_pb2.ErrorDetail.FromString(any_.value)
    except DecodeError:
        return None
    return None


def details_from_metadata(metadata):
    """The ErrorDetail in a call's trailing metadata (pairs), or None."""
    for key, value in metadata or ():
        if key == DETAILS_KEY:
            return decode_status_details(value)
    return None


class PmdError(Exception):
    """A call failed (or the SDK refused to go on, `local` True).

    code      grpc.StatusCode of the call (the SDK's own checks use the
              nearest one: DATA_LOSS for a CRC that never matched,
              DEADLINE_EXCEEDED for a wait that ran out, INVALID_ARGUMENT
              for an argument it refused before sending)
    message   the status message ("401 recipe_invalid: recipe.fringes.steps: ...")
    fault     the fault's number of docs/errors.md; 0 for an API-level
              error (a missing token, a bad page token) or no detail
    name      the fault's name ("recipe_invalid"); "" when fault is 0
    field     the field to blame ("wafer_id", "recipe.fringes.steps",
              "authorization"); "" when none
    reason    why, for a person
    action    what the operator does about it; "" for fault 0
    detail    the pmd.v1.ErrorDetail itself, or None when the status had none
    local     True when the SDK raised it without an answer from pmdd saying so
    """

    def __init__(self, code, message="", detail=None, local=False):
        self.code = code
        self.message = message or ""
        self.detail = detail
        self.local = local
        d = detail if detail is not None else errors_pb2.ErrorDetail()
        self.fault = d.code
        self.name = d.name
        self.field = d.field
        self.reason = d.reason
        self.action = d.action
        super().__init__(str(self))

    @classmethod
    def from_rpc_error(cls, error):
        """A PmdError from a grpc.RpcError (which is also a grpc.Call)."""
        code = error.code() if hasattr(error, "code") else grpc.StatusCode.UNKNOWN
        message = error.details() if hasattr(error, "details") else str(error)
        metadata = error.trailing_metadata() if hasattr(error, "trailing_metadata") else None
        err = cls(code, message, details_from_metadata(metadata))
        err.__cause__ = error
        return err

    @classmethod
    def local_error(cls, code, field, reason):
        """An error the SDK raises itself, shaped like the daemon's."""
        detail = errors_pb2.ErrorDetail(field=field, reason=reason)
        return cls(code, f"{field}: {reason}" if field else reason, detail, local=True)

    @property
    def code_name(self):
        """The status code's name: "INVALID_ARGUMENT"."""
        return self.code.name if isinstance(self.code, grpc.StatusCode) else str(self.code)

    @property
    def is_transport(self):
        """UNAVAILABLE without a detail: the connection, not the tool (SPEC.md:
        a 2xx hardware fault is UNAVAILABLE too, but carries its detail)."""
        return self.code == grpc.StatusCode.UNAVAILABLE and self.detail is None and not self.local

    def __str__(self):
        text = self.message
        if not text and self.detail is not None:
            parts = [p for p in (" ".join(x for x in (str(self.fault) if self.fault else "", self.name) if x),
                                 self.field, self.reason) if p]
            text = ": ".join(parts)
        return f"{self.code_name}: {text}" if text else self.code_name

    def __repr__(self):
        return (f"PmdError(code={self.code_name}, fault={self.fault}, name={self.name!r}, "
                f"field={self.field!r}, reason={self.reason!r})")
