"""What every Zenoh payload codec shares: :class:`CodecError`, the bounded number types of the
wire (``msgspec`` annotations), the one JSON encoder, and the decoding that turns every
``msgspec`` failure into a :class:`CodecError` naming the field.

The messages are :mod:`fleet.codecs` (agent state, coverage), :mod:`fleet.missioncodec` and
:mod:`fleet.sensorcodecs`.
"""

from __future__ import annotations

from typing import Annotated, Any

import msgspec
import numpy as np

from covernet import geometry
from fleet.errors import FleetError
from fleet.ids import MAX_AGENT_ID

#: Largest payload a decoder accepts, bytes (a 10^6-target answer is 32 MB).
MAX_PAYLOAD = 64 * 1024 * 1024
#: Largest coordinate magnitude accepted anywhere, metres: well past any real mission.
MAX_COORD_M = geometry.MAX_COORD_M


class CodecError(FleetError):
    """A payload that does not decode to a valid message."""


#: A coordinate anywhere on the wire, metres (m/s for a velocity).
Coord = Annotated[float, msgspec.Meta(ge=-MAX_COORD_M, le=MAX_COORD_M)]
Vec3 = tuple[Coord, Coord, Coord]
AgentId = Annotated[int, msgspec.Meta(ge=1, le=MAX_AGENT_ID)]
Count = Annotated[int, msgspec.Meta(ge=0, lt=2**53)]
SimTime = Annotated[float, msgspec.Meta(ge=-1e10, le=1e10)]


def _numpy_scalar(obj: Any) -> Any:
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    raise NotImplementedError(f"cannot encode {type(obj).__name__}")


#: The one JSON encoder of the fleet's messages (numpy scalars become plain numbers).
ENCODER = msgspec.json.Encoder(enc_hook=_numpy_scalar)


def decode_struct(decoder: msgspec.json.Decoder, payload: bytes) -> Any:
    """``payload`` (JSON, at most :data:`MAX_PAYLOAD` bytes) decoded by ``decoder``.

    Raises:
        CodecError: too large, not JSON, or not the Struct (the message names the field).
    """
    if len(payload) > MAX_PAYLOAD:
        raise CodecError(f"payload of {len(payload)} bytes is too large")
    try:
        return decoder.decode(payload)
    except msgspec.ValidationError as exc:
        raise CodecError(str(exc)) from None
    except msgspec.DecodeError as exc:
        raise CodecError(f"not JSON: {str(exc)[:120]}") from None


def check_id(agent_id: int, expected_id: int | None) -> None:
    """Refuse a message naming ``agent_id`` that came on agent ``expected_id``'s key (None:
    any agent may send it).

    Raises:
        CodecError: the ids differ.
    """
    if expected_id is not None and agent_id != expected_id:
        raise CodecError(f"id: {agent_id} published on agent {expected_id}'s key")


def to_builtins(obj: Any) -> Any:
    """``obj`` (Structs, numpy scalars inside) as the dicts, lists and numbers :data:`ENCODER`
    would write, keys absent where a field is ``UNSET``."""
    return msgspec.to_builtins(obj, enc_hook=_numpy_scalar)
