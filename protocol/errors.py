"""Every way a message can be bad is one subclass of ``ProtocolError``.

Decoding raises nothing else, so a long-running process can catch
``ProtocolError``, log it, count it by class and keep serving.
"""


class ProtocolError(ValueError):
    """Base class: a message could not be encoded or decoded."""


class MalformedMessage(ProtocolError):
    """The bytes are not a frame of this codec (bad magic, truncated, garbage)."""


class SchemaVersionError(ProtocolError):
    """The frame carries a schema version this build does not speak."""


class UnknownMessageType(ProtocolError):
    """The frame names a message type this build does not know."""


class PayloadTooLarge(ProtocolError):
    """The frame, or one of its parts, exceeds a configured size limit."""


class FieldError(ProtocolError):
    """A field is missing, unexpected, or has the wrong type or range."""


class ArrayDtypeError(FieldError):
    """An array field has a dtype the schema does not allow."""


class ArrayShapeError(FieldError):
    """An array field has the wrong number of dimensions or the wrong size."""


class InconsistentLengths(FieldError):
    """Fields that must agree in their dimensions do not."""


class NonFiniteValue(FieldError):
    """A field that must be finite holds NaN or infinity."""
