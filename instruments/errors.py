"""Exceptions raised by the drivers, each with a plain message naming the instrument."""


class InstrumentError(Exception):
    """Base class of every driver error."""


class InstrumentTimeout(InstrumentError):
    """The instrument did not answer in time."""


class InstrumentUnreachable(InstrumentError):
    """The resource or port could not be opened."""


class WrongInstrument(InstrumentError):
    """Something answered, but it is not the instrument the driver drives."""


class ProtocolError(InstrumentError):
    """The instrument answered in a way the protocol does not allow."""
