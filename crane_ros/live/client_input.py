"""What a Foxglove client may publish into the graph: setpoints on ``/crane/setpoint``.

A client (the Foxglove app's Publish panel) advertises a channel, then sends messages on it.
Only ``/crane/setpoint`` with the ``sensor_msgs/msg/JointState`` schema, in CDR (what the app
sends to a ROS 2 server) or JSON (``{"name": ["trolley_x"], "position": [5.0]}``), is
accepted. Each message is checked by the controller's rule
(:func:`crane_ros.plant.workspace.setpoint_targets`: a non-empty subset of the actuated joints,
each once, finite values; the short names ``trolley``, ``x``, ... are read as with
``crane-sil setpoint``); the controller then checks the workspace and answers on
``/crane/target`` or ``/crane/fault`` as for every setpoint. Refused input goes to ``refuse``
with the reason and changes nothing. The header stamp a client sends is not used: the node
stamps each setpoint just after the latest state, as ``crane-sil setpoint`` does.
"""

from __future__ import annotations

from collections.abc import Callable
import json
import math
from typing import Any

from crane_ros.contract import names
from crane_ros.contract.decode import Rejected
from crane_ros.plant.workspace import setpoint_targets, Workspace

__all__ = ['ENCODINGS', 'SCHEMA_NAMES', 'ClientInput', 'parse_setpoint']

#: Message encodings a client may publish in (the server's ``supportedEncodings``).
ENCODINGS = ('cdr', 'json')
#: Schema names of a setpoint channel.
SCHEMA_NAMES = frozenset({'sensor_msgs/msg/JointState', 'sensor_msgs/JointState'})

_UNBOUNDED = Workspace((-math.inf, math.inf), (-math.inf, math.inf), (-math.inf, math.inf))


def _fields(encoding: str, data: bytes) -> tuple[list[str], list[float]]:
    """``(name, position)`` of a JointState in ``encoding``, or :class:`Rejected`."""
    if encoding == 'cdr':
        from crane_ros.contract.cdr import CdrError, decode_joint_state
        try:
            js = decode_joint_state(bytes(data))
        except (CdrError, ValueError) as exc:
            raise Rejected(f'not a CDR sensor_msgs/msg/JointState: {exc}') from None
        return list(js.name), list(js.position)
    if encoding == 'json':
        try:
            msg = json.loads(bytes(data).decode('utf-8'))
        except (UnicodeDecodeError, ValueError) as exc:
            raise Rejected(f'not JSON: {exc}') from None
        if not isinstance(msg, dict):
            raise Rejected('a JSON setpoint must be an object with name and position')
        name, position = msg.get('name', []), msg.get('position', [])
        if not (isinstance(name, list) and all(isinstance(n, str) for n in name)):
            raise Rejected('name must be a list of joint names')
        if not (isinstance(position, list) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in position)):
            raise Rejected('position must be a list of numbers')
        return name, [float(v) for v in position]
    raise Rejected(f'encoding {encoding!r} is not accepted (accepted: {", ".join(ENCODINGS)})')


def parse_setpoint(encoding: str, schema_name: str, data: bytes) -> dict[str, float]:
    """The targets ``{joint: value}`` of a client's setpoint message.

    Raises
    ------
    Rejected
        With the reason: another schema or encoding, an undecodable message, no joint,
        unknown or repeated joints, a length mismatch, a non-finite value.
    """
    if schema_name not in SCHEMA_NAMES:
        raise Rejected(f'schema {schema_name!r} is not sensor_msgs/msg/JointState')
    joints, positions = _fields(encoding, data)
    joints = [names.JOINT_ALIASES.get(j, j) for j in joints]
    axes = setpoint_targets(joints, positions, names.ACTUATED_JOINTS, _UNBOUNDED)
    return {names.ACTUATED_JOINTS[i]: v for i, v in sorted(axes.items())}


try:   # the server's listener protocol (default methods for every callback)
    from foxglove.websocket import ServerListener as _Listener
except ImportError:   # pragma: no cover - foxglove-sdk missing: the node says so
    _Listener = object   # type: ignore[assignment,misc]


class ClientInput(_Listener):
    """The server's listener: client channels, and the setpoints sent on them.

    Parameters
    ----------
    accept
        Called with the targets of each accepted setpoint and the client's id.
    refuse
        Called with one line naming the client and the reason, for each refused message.
    """

    def __init__(self, accept: Callable[[dict[str, float], int], None],
                 refuse: Callable[[str], None]):
        self._accept = accept
        self._refuse = refuse
        self._channels: dict[tuple[int, int], tuple[str, str, str]] = {}
        self.accepted = 0
        self.refused = 0

    def on_client_advertise(self, client: Any, channel: Any) -> None:
        key = (int(client.id), int(channel.id))
        self._channels[key] = (str(channel.topic), str(channel.encoding),
                               str(channel.schema_name))
        if channel.topic != names.TOPIC_SETPOINT:
            self._refused(client, f'advertised {channel.topic}: only {names.TOPIC_SETPOINT} '
                                  'is accepted, its messages will be refused')

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        self._channels.pop((int(client.id), int(client_channel_id)), None)

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        try:
            self.handle(int(client.id), int(client_channel_id), bytes(data))
        except Exception as exc:   # never into the server's thread
            self._refused(client, f'message not handled: {exc!r}')

    def handle(self, client_id: int, channel_id: int, data: bytes) -> dict[str, float] | None:
        """Check one client message; the accepted targets, or None (refused)."""
        channel = self._channels.get((client_id, channel_id))
        if channel is None:
            self._refused_id(client_id, f'message on channel {channel_id}, which it did not '
                                        'advertise')
            return None
        topic, encoding, schema = channel
        if topic != names.TOPIC_SETPOINT:
            self._refused_id(client_id, f'message on {topic}: only {names.TOPIC_SETPOINT} '
                                        'is accepted')
            return None
        try:
            targets = parse_setpoint(encoding, schema, data)
        except Rejected as exc:
            self._refused_id(client_id, f'setpoint refused: {exc}')
            return None
        self.accepted += 1
        self._accept(targets, client_id)
        return targets

    def _refused(self, client: Any, text: str) -> None:
        self._refused_id(int(getattr(client, 'id', -1)), text)

    def _refused_id(self, client_id: int, text: str) -> None:
        self.refused += 1
        self._refuse(f'client {client_id}: {text}')
