"""Typed errors of meshattn calls, carrying the server's google.rpc details.

Every failed call raises a subclass of MeshAttnError named after its gRPC code; `field` (from
google.rpc.BadRequest), `retry_delay` (seconds, from google.rpc.RetryInfo) and `reason` (from
google.rpc.ErrorInfo) are filled when the server sent them.
"""
import grpc


class MeshAttnError(Exception):
    """A failed meshattn call: `code` (grpc.StatusCode), `message`, and the standard details."""

    def __init__(self, code, message, field=None, description=None, retry_delay=None, reason=None, metadata=None):
        super().__init__("%s: %s" % (code.name, message))
        self.code = code
        self.message = message
        self.field = field  # the offending request field, e.g. "pose"
        self.description = description  # why that field is invalid
        self.retry_delay = retry_delay  # seconds the server asks to wait before retrying
        self.reason = reason  # UPPER_SNAKE_CASE reason, e.g. "QUEUE_FULL"
        self.metadata = metadata or {}


class InvalidArgument(MeshAttnError):
    pass


class NotFound(MeshAttnError):
    pass


class ResourceExhausted(MeshAttnError):
    pass


class Unavailable(MeshAttnError):
    pass


class DeadlineExceeded(MeshAttnError):
    pass


class FailedPrecondition(MeshAttnError):
    pass


class DataLoss(MeshAttnError):
    pass


class Cancelled(MeshAttnError):
    pass


class Unauthenticated(MeshAttnError):
    pass


class PermissionDenied(MeshAttnError):
    pass


_BY_CODE = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgument,
    grpc.StatusCode.NOT_FOUND: NotFound,
    grpc.StatusCode.RESOURCE_EXHAUSTED: ResourceExhausted,
    grpc.StatusCode.UNAVAILABLE: Unavailable,
    grpc.StatusCode.DEADLINE_EXCEEDED: DeadlineExceeded,
    grpc.StatusCode.FAILED_PRECONDITION: FailedPrecondition,
    grpc.StatusCode.DATA_LOSS: DataLoss,
    grpc.StatusCode.CANCELLED: Cancelled,
    grpc.StatusCode.UNAUTHENTICATED: Unauthenticated,
    grpc.StatusCode.PERMISSION_DENIED: PermissionDenied,
}

_DETAIL_TYPES = "type.googleapis.com/google.rpc."


def from_rpc_error(error):
    """The typed error of a grpc.RpcError, with the details of its grpc-status-details-bin trailer."""
    from meshattn._rpc import status_pb2  # generated when the package is built

    code = error.code() if callable(getattr(error, "code", None)) else grpc.StatusCode.UNKNOWN
    message = error.details() if callable(getattr(error, "details", None)) else str(error)
    kwargs = {}
    trailers = error.trailing_metadata() if callable(getattr(error, "trailing_metadata", None)) else None
    details = dict(trailers or ()).get("grpc-status-details-bin")
    if details:
        status = status_pb2.Status.FromString(details)
        for any_detail in status.details:
            kind = any_detail.type_url[len(_DETAIL_TYPES):] if any_detail.type_url.startswith(_DETAIL_TYPES) else ""
            if kind == "BadRequest":
                bad = status_pb2.BadRequest.FromString(any_detail.value)
                if bad.field_violations:
                    kwargs["field"] = bad.field_violations[0].field
                    kwargs["description"] = bad.field_violations[0].description
            elif kind == "RetryInfo":
                delay = status_pb2.RetryInfo.FromString(any_detail.value).retry_delay
                kwargs["retry_delay"] = delay.seconds + delay.nanos * 1e-9
            elif kind == "ErrorInfo":
                info = status_pb2.ErrorInfo.FromString(any_detail.value)
                kwargs["reason"] = info.reason
                kwargs["metadata"] = dict(info.metadata)
    return _BY_CODE.get(code, MeshAttnError)(code, message, **kwargs)
