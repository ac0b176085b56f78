"""What a run is asked to do and what came of it: :class:`RunOptions`, :class:`RunResult`, exit
codes (:mod:`crane_ros.launcher.runner` runs it)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
import sys
from typing import TextIO

from crane_ros.launcher import graph
from crane_ros.launcher.process import ChildExit
from crane_ros.runconfig.scenario import Scenario

__all__ = [
    'EXIT_FAILED',
    'EXIT_OK',
    'EXIT_SIGINT',
    'EXIT_SIGTERM',
    'EXIT_USAGE',
    'LaunchError',
    'RefusedInput',
    'RunOptions',
    'RunResult',
    'Say',
]

#: How the launcher prints a message line for the user (progress-aware).
Say = Callable[[str], None]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
EXIT_SIGINT, EXIT_SIGTERM = 130, 143


class LaunchError(RuntimeError):
    """The graph cannot be started (e.g. a required node is not installed)."""


class RefusedInput(LaunchError):
    """The run is refused before it starts (exit 2): an unusable ``--out``, a domain in use."""


@dataclass
class RunOptions:
    """What to run and how (the CLI fills it in)."""

    scenario: Scenario
    scenario_file: str | None = None
    out_dir: Path = Path('runs')
    record: bool = True
    layout: graph.Layout | None = None
    controller_command: str | None = None   # --controller-command: the foreign controller
    domain_id: int | None = None
    join_domain: bool = False         # run on a domain another graph already uses, on purpose
    discovery_range: str = 'LOCALHOST'
    static_peers: str | None = None
    open_ended: bool = False          # crane-sil up: run until Ctrl-C
    keep_going: bool = False          # a fault / optional node exit is reported, run goes on
    max_recoverable: int = 20         # recoverable faults (command_timeout, stale_state) tolerated
    startup_timeout: float = 60.0     # [s wall] until the first state
    ready_timeout: float = 30.0       # [s wall] for discovery of the whole graph (then warn)
    settle_time: float = 0.3          # [s wall] after full discovery, before the plant starts
    stall_timeout: float = 10.0       # [s wall] without a new state once started
    stop_timeout: float = 5.0         # [s wall] for the whole ordered shutdown
    freeze_time: float = 0.5          # [s wall] producers SIGSTOPped so the recorder catches up
    tail_timeout: float = 5.0         # [s wall] at most frozen until the recorder has the tail
    tail_grace: float = 1.0           # [s wall] lock-step: then for the other topics' tails
    analyze: bool = True
    tty: bool | None = None
    progress_interval: float = 5.0
    argv: Sequence[str] = field(default_factory=lambda: list(sys.argv))
    write_state_file: bool = True
    stream: TextIO | None = None      # progress + messages (default stderr)
    out: TextIO | None = None         # results (default stdout)
    live: object | None = None        # crane_ros.live.config.LiveParams: the live view, or off


@dataclass
class RunResult:
    """Outcome of :func:`run`."""

    exit_code: int
    run_dir: Path | None = None
    bag: Path | None = None
    domain_id: int | None = None
    join_domain: bool = False         # run on a domain another graph already uses, on purpose
    reason: str = ''
    fault: str = ''                   # the first fatal fault, node death, stall or failed start
    duration_reached: bool = False    # graph time reached the duration while the run was watched
    cause: str = ''                   # an operating-system cause of a failure (outcome.py)
    graph_time: float = 0.0
    states: int = 0
    stale_steps: int = 0              # the plant's counter: steps without a fresh command
    late_commands: int | None = None  # from the bag (metrics.run.bag_command_timing)
    missed_commands: int | None = None
    recoverable_faults: int = 0
    rejected_setpoints: int = 0       # setpoint_rejected answers (not counted as faults)
    last_stamp_ns: int | None = None  # the latest state the launcher saw
    recorder_stamp_ns: int | None = None   # the latest state the recorder reported written
    states_recorded: int | None = None     # /crane/joint_states in the bag's metadata.yaml
    pids: list[int] = field(default_factory=list)
    exits: list[ChildExit] = field(default_factory=list)
    metrics: str = ''
    plots: list[Path] = field(default_factory=list)
