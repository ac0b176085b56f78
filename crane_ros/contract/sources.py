"""Which publisher a node believes on a contract topic: the run token in ``header.frame_id``.

rclpy (Jazzy) gives a subscription callback or ``take`` no publisher identity: its message
info holds ``source_timestamp``, ``received_timestamp``, ``publication_sequence_number`` and
``reception_sequence_number`` only. The identity a message carries is therefore a token in
its ``header.frame_id``: ``crane-sil`` draws one per run (:func:`new_run_token`) and gives it
to the graph's processes as ``CRANE_RUN_TOKEN``, derived from the scenario (so that identical
runs record identical bytes); every publisher of the graph stamps it on the topics of
:data:`TOKEN_TOPICS`: the controller its commands and references, the plant its joint states,
swing states and payload, the tuner its lambda1.
A :class:`SourceBinding` with a token believes only messages that carry it; without one (a
node started by hand, an external controller) it binds to the ``frame_id`` of the first
message and believes only that one from then on. Everything else is counted (``foreign``),
never applied. :class:`TopicSources` is the one check every consumer makes ("is this ours",
per topic); its counts go on each node's ``/diagnostics`` as ``foreign <topic>``.
``docs/security.md`` has the trust model and its limits.
"""

from __future__ import annotations

from collections.abc import Mapping
import hashlib
import secrets
import struct

from crane_ros.contract import names
from crane_ros.contract.cdr import JointStateDecoder, JointStateEncoder

__all__ = ['RUN_TOKEN_ENV', 'TOKEN_TOPICS', 'SourceBinding', 'TopicSources', 'frame_id_from_cdr',
           'new_run_token', 'payload_frame_id', 'run_token', 'state_decoders', 'state_encoders']

#: environment variable that carries the run token to the graph's processes
RUN_TOKEN_ENV = 'CRANE_RUN_TOKEN'

#: the topics whose ``header.frame_id`` is the run token (their consumers believe only it)
TOKEN_TOPICS = (names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_PAYLOAD,
                names.TOPIC_EFFORT_COMMAND, names.TOPIC_REFERENCE, names.TOPIC_LAMBDA1)
#: ``header.frame_id`` of ``/crane/payload`` without a token (a plant started by hand)
PAYLOAD_FRAME = 'crane'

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


def payload_frame_id(token: str | None) -> str:
    """``header.frame_id`` of the plant's ``/crane/payload``: the run token, else ``crane``."""
    return token or PAYLOAD_FRAME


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


class TopicSources:
    """The "is this ours" check of a node that takes several of :data:`TOKEN_TOPICS` over
    DDS: one :class:`SourceBinding` per topic (the run token, or each topic's first source),
    and the foreign counts per topic for ``/diagnostics``."""

    def __init__(self, token: str | None, topics: tuple[str, ...]):
        self.bindings = {t: SourceBinding(token) for t in topics}

    def admit(self, topic: str, data: bytes) -> bool:
        """Whether the CDR bytes ``data`` received on ``topic`` are this run's (a topic
        without a binding is always admitted)."""
        binding = self.bindings.get(topic)
        return binding is None or binding.admit(frame_id_from_cdr(data))

    def admit_frame(self, topic: str, frame_id: str) -> bool:
        """:meth:`admit` for a deserialised message's ``header.frame_id``."""
        binding = self.bindings.get(topic)
        return binding is None or binding.admit(frame_id)

    def foreign(self) -> dict[str, int]:
        """Messages refused so far, per topic (every bound topic, zeros included)."""
        return {t: b.foreign for t, b in self.bindings.items()}

    def total(self) -> int:
        """Messages refused so far on all topics."""
        return sum(b.foreign for b in self.bindings.values())
