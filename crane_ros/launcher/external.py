"""A foreign controller (``--controller external``): what the graph waits for, and the user's
process of ``--controller-command`` (no rclpy).

In this mode ``crane_controller`` only validates setpoints, answers them on ``/crane/target``
and publishes the reference; a node of the user's own, in any language, publishes
``/crane/effort_command`` (docs/contract.md, section 13). The launcher lays the graph out
with ``crane_controller`` in a process of its own (:func:`crane_ros.launcher.graph.
external_layout`), so the plant takes the commands over DDS, and lets the plant start only
once it sees the foreign node: a publisher of the commands and a subscription of the states
(:data:`WAITING_FOR`), within ``--startup-timeout``.

With ``--controller-command "CMD ARGS"`` the launcher starts that process itself
(:func:`command_spec`): split like a shell would (:func:`shlex.split`, no shell), in the
launcher's working directory, with the graph's environment (:func:`command_env`), its output in
``logs/external_controller.log``; it is stopped with the graph's own processes, exactly as
they are (:meth:`crane_ros.launcher.process.ProcessManager.stop`: SIGINT, then SIGKILL of its
process group once its share of the stop budget is spent; SIGTERM if the launcher itself
dies), and its death before the end of the run is a failure that names it.
"""

from __future__ import annotations

from collections.abc import Mapping
import os
from pathlib import Path
import shlex
import shutil

from crane_ros.contract import names
from crane_ros.launcher.process import ProcessSpec

__all__ = [
    'COMMAND_PROCESS',
    'MODE_ENV',
    'PARAMS_FILE_ENV',
    'RUN_DIR_ENV',
    'USE_SIM_TIME_ENV',
    'WAITING_FOR',
    'command_argv',
    'command_env',
    'command_spec',
    'hand_start_message',
]

#: The name of the user's process (its log: ``logs/external_controller.log``).
COMMAND_PROCESS = 'external_controller'

USE_SIM_TIME_ENV = 'CRANE_USE_SIM_TIME'
"""``1`` in lock-step, ``0`` in real time: run the node with ``use_sim_time`` so."""
MODE_ENV = 'CRANE_MODE'
"""``lockstep`` or ``realtime``."""
PARAMS_FILE_ENV = 'CRANE_PARAMS_FILE'
"""The run's parameter file (ROS 2 ``--params-file`` format; docs/contract.md, section 12)."""
RUN_DIR_ENV = 'CRANE_RUN_DIR'
"""The run directory."""

#: What the start gate waits for from the foreign controller, as the messages say it.
WAITING_FOR = (f'a publisher of {names.TOPIC_EFFORT_COMMAND} (sensor_msgs/msg/JointState, '
               'RELIABLE, VOLATILE, KEEP_LAST 10 or more) and its subscription of '
               f'{names.TOPIC_JOINT_STATES} (RELIABLE, VOLATILE, KEEP_LAST 10 or more)')


def command_argv(command: str) -> tuple[str, ...]:
    """The argument vector of ``--controller-command`` (split as a POSIX shell would).

    Raises
    ------
    ValueError
        Empty, unbalanced quotes, or an executable that is neither on ``PATH`` nor an
        executable file (refused before anything starts, naming it).
    """
    try:
        argv = shlex.split(command)
    except ValueError as exc:
        raise ValueError(f'--controller-command: {exc} in {command!r}') from None
    if not argv:
        raise ValueError('--controller-command: empty command')
    exe = argv[0]
    if os.sep in exe:
        if not (Path(exe).is_file() and os.access(exe, os.X_OK)):
            raise ValueError(f'--controller-command: {exe!r} is not an executable file')
    elif shutil.which(exe) is None:
        raise ValueError(f'--controller-command: {exe!r} not found on PATH')
    return tuple(argv)


def command_spec(command: str) -> ProcessSpec:
    """The user's process: critical (its death fails the run), stopped with the graph's
    nodes (before the recorder). It runs in the launcher's working directory, so relative
    paths in the command mean what they meant where it was typed."""
    argv = command_argv(command)
    return ProcessSpec(name=COMMAND_PROCESS, argv=argv,
                       nodes=(f'the external controller {shlex.join(argv)!r}',),
                       stop_order=0, critical=True, ours=False)


def command_env(env: Mapping[str, str], *, lockstep: bool, params_file: Path,
                run_dir: Path) -> dict[str, str]:
    """The graph's environment (domain, discovery range, transport profile, ROS log
    directory) and the run's facts a node may need."""
    out = dict(env)
    out[USE_SIM_TIME_ENV] = '1' if lockstep else '0'
    out[MODE_ENV] = 'lockstep' if lockstep else 'realtime'
    out[PARAMS_FILE_ENV] = str(params_file)
    out[RUN_DIR_ENV] = str(run_dir)
    return out


#: The variables a node needs to join the graph (docs/contract.md, section 14).
_JOIN_VARIABLES = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS',
                   'FASTRTPS_DEFAULT_PROFILES_FILE')


def hand_start_message(env: Mapping[str, str]) -> str:
    """What ``--controller external`` without ``--controller-command`` tells the user: the
    environment to start the node in (a shell line) and what the plant waits for."""
    exports = ' '.join(f'{k}={shlex.quote(env[k])}' for k in _JOIN_VARIABLES if env.get(k))
    return ('crane-sil: --controller external: start your controller node now, in this '
            f'environment:\n  export {exports}\ncrane-sil: the plant waits for {WAITING_FOR}')
