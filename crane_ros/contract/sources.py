"""Which publisher a node believes on a contract topic: the run token in ``header.frame_id``.

rclpy (Jazzy) gives a subscription callback or ``take`` no publisher identity: its message
info holds ``source_timestamp``, ``received_timestamp``, ``publication_sequence_number`` and
``reception_sequence_number`` only. The identity a message carries is therefore a token in
its ``header.frame_id``: ``crane-sil`` draws one per run (:func:`new_run_token`) and gives it
to the graph's processes as ``CRANE_RUN_TOKEN``, derived from the scenario (so that identical
runs record identical bytes); the controller stamps its commands with it, the plant its joint
and swing states.
A :class:`SourceBinding` with a token believes only messages that carry it; without one (a
node started by hand, an external controller) it binds to the ``frame_id`` of the first
message and believes only that one from then on. Everything else is counted (``foreign``),
never applied. ``docs/security.md`` has the trust model and its limits.
"""

from __future__ import annotations

from collections.abc import Mapping
import hashlib
import secrets
import struct

from crane_ros.contract import names
from crane_ros.contract.cdr import JointStateDecoder, JointStateEncoder

__all__ = ['RUN_TOKEN_ENV', 'SourceBinding', 'frame_id_from_cdr', 'new_run_token', 'run_token',
           'state_decoders', 'state_encoders']

#: environment variable that carries the run token to the graph's processes
RUN_TOKEN_ENV = 'CRANE_RUN_TOKEN'

_U32 = (struct.Struct('>I'), struct.Struct('<I'))


def new_run_token(identity: str | None = None) -> str:
    """A run token: ``crane-`` and 16 hex digits, from ``identity`` (the same for the same
    text: identical lock-step runs stay byte-identical) or random (None).

    Not a secret either way: every command on DDS carries it.
    """
    if identity is None:
        return 'crane-' + secrets.token_hex(8)
    return 'crane-' + hashlib.sha256(identity.encode('utf-8')).hexdigest()[:16]


def run_token(env: Mapping[str, str]) -> str | None:
    """The run token of this process (None: none given)."""
    return env.get(RUN_TOKEN_ENV) or None


def state_encoders(token: str | None) -> tuple[JointStateEncoder, JointStateEncoder]:
    """The plant's joint- and swing-state encoders, ``header.frame_id`` = ``token``."""
    return (JointStateEncoder(*names.LAYOUT_JOINT_STATES, frame_id=token or ''),
            JointStateEncoder(*names.LAYOUT_SWING_STATES, frame_id=token or ''))


def state_decoders(token: str | None) -> tuple[JointStateDecoder, JointStateDecoder]:
    """Fast decoders of the plant's joint and swing states as :func:`state_encoders` writes
    them (a state with another ``frame_id`` takes the general decoder)."""
    return (JointStateDecoder(*names.LAYOUT_JOINT_STATES, frame_id=token or ''),
            JointStateDecoder(*names.LAYOUT_SWING_STATES, frame_id=token or ''))


def frame_id_from_cdr(data: bytes) -> str | None:
    """``header.frame_id`` of a CDR-encoded stamped message (None: malformed)."""
    if len(data) < 16:
        return None
    (size,) = _U32[data[1] & 1].unpack_from(data, 12)
    if size == 0 or 16 + size > len(data) or data[15 + size] != 0:
        return None
    try:
        return data[16:15 + size].decode('utf-8')
    except UnicodeDecodeError:
        return None


class SourceBinding:
    """Believe one source on a topic: ``token``, or (None) the first ``frame_id`` seen."""

    def __init__(self, token: str | None):
        self.bound = token
        self.foreign = 0                   # messages refused: another source
        self.first_foreign: str | None = None

    def admit(self, frame_id: str | None) -> bool:
        """Whether a message with this ``frame_id`` comes from the bound source (binds the
        first one when no token was given; a malformed one is foreign)."""
        if frame_id is not None and self.bound is None:
            self.bound = frame_id
        if frame_id is not None and frame_id == self.bound:
            return True
        self.foreign += 1
        if self.first_foreign is None:
            self.first_foreign = repr(frame_id)
        return False
