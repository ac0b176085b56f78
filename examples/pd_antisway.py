"""A PD law with anti-sway feedback for crane_ros: the worked example of docs/controllers.md.

Run it (from the repository root) against the SIL plant, as a file plugin:

    crane-sil run paper_5_1_step --controller examples/pd_antisway.py:PdAntiSway
    crane-sil run paper_5_1_step --controller examples/pd_antisway.py:PdAntiSway \\
        --controller-param sway_gain=0.0        # without anti-sway, to compare

It imports nothing from crane_ros: the SIL hands it a ``model`` (the crane's nominal
masses, limits and geometry) and, each step, the time, the 12-state and the reference.
"""

from __future__ import annotations

import math


class PdAntiSway:
    """Trolley and bridge: PD on the reference plus swing-rate damping; drum: PD + gravity.

    Each axis is a mass ``m`` driven to its reference with a critically damped PD loop of
    bandwidth ``omega`` (stiffness ``m omega^2``, damping ``2 m omega``) plus the reference's
    acceleration as feed-forward; the payload, a pendulum of length ``l`` (the cable), also
    gets the acceleration of the swing the ``flat`` reference plans (``m_c l thx''``).
    Pushing the trolley against the swing rate beyond the planned one,
    ``-sway_gain m_c l (thx' - thx'_planned)``, damps what the plan did not ask for.
    The drum holds the payload's weight, ``-m_c g r cos(thx) cos(thy)``.

    Parameters
    ----------
    model
        The crane as the SIL describes it (``crane_ros.control.CraneModel``).
    omega
        Bandwidth of the trolley and bridge loops [rad/s].
    omega_drum
        Bandwidth of the drum loop [rad/s].
    sway_gain
        Weight of the swing-rate damping [-]; 0 = a plain PD law.
    """

    def __init__(self, model, omega: float = 1.2, omega_drum: float = 4.0,
                 sway_gain: float = 1.0) -> None:
        self.model = model
        self.omega = omega
        self.omega_drum = omega_drum
        self.sway_gain = sway_gain
        m = model
        # what each actuator moves: the trolley carries the payload, the bridge carries
        # trolley and payload, the drum turns against the payload hanging on its radius
        self.mass = (m.m_t + m.m_c, m.m_b + m.m_t + m.m_c, m.J + m.m_c * m.r ** 2)

    def step(self, t, x, ref):
        """Trolley force [N], bridge force [N], drum torque [N m] for state ``x`` at ``t``."""
        m = self.model
        cable = m.cable_length(x)
        efforts = []
        for axis in range(3):
            mass = self.mass[axis]
            omega = self.omega_drum if axis == 2 else self.omega
            error = ref.pos[axis] - x[axis]
            rate_error = ref.vel[axis] - x[6 + axis]
            u = mass * (omega ** 2 * error + 2.0 * omega * rate_error)
            if axis < 2:            # swing x follows the trolley, swing y the bridge
                planned_rate, planned_acc = 0.0, 0.0
                if ref.swing is not None:
                    planned_rate, planned_acc = ref.swing.vel[axis], ref.swing.acc[axis]
                # feed-forward: the carriage's mass follows the reference, the payload
                # follows it plus its planned swing (x_c = x + l sin(thx))
                u += mass * ref.acc[axis] + m.m_c * cable * planned_acc
                u -= self.sway_gain * m.m_c * cable * (x[9 + axis] - planned_rate)
            else:
                u += mass * ref.acc[axis]
            efforts.append(u)
        efforts[2] += -m.m_c * m.g * m.r * math.cos(x[3]) * math.cos(x[4])
        return efforts

    def diagnostics(self):
        """Shown on /diagnostics and recorded: the gains in force."""
        return {'omega [rad/s]': self.omega, 'sway gain [-]': self.sway_gain}
