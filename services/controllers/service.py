"""Controller participant: hosts any joint-space law and a precomputed reference trajectory."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from messages import JointCommand, JointState
from services.controllers.trajectories import SampledTrajectory
from services.runtime.participant import InputSample, Participant, PortSpec, ports


class ControlLaw(Protocol):
    """What the participant needs of a law (see services.controllers.laws)."""

    def compute(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        q_des: np.ndarray,
        dq_des: np.ndarray,
        ddq_des: np.ndarray,
    ) -> np.ndarray: ...


class ControllerParticipant(Participant):
    """Feedthrough participant: state of step k in, torque command of step k out.

    Outputs ``command`` (JointCommand, mode "torque", or "voltage" for a voltage law) and
    ``desired`` (JointState with q = q_des, dq = dq_des, tau = the commanded joint torque
    (for a voltage law: the torque the voltages stand for; for a law with ``last_torque``,
    that per-joint torque), ee_pos = ee_des) so a recording has the reference next to the
    measurement. The command has ``law.command_size`` entries when the law has fewer
    actuators than joints (series elastic actuators), one per joint otherwise. Before any
    state is visible, and when a state of the wrong size arrives, it commands zero torque and
    counts the step; the plant's own checks then see a well-formed zero command rather than
    garbage.
    """

    feedthrough = True
    inputs = ports(PortSpec("state", JointState))
    outputs = ports(PortSpec("command", JointCommand), PortSpec("desired", JointState))

    def __init__(self, law: ControlLaw, trajectory: SampledTrajectory) -> None:
        self.law = law
        # "voltage" for laws that map their torque through a motor model (laws.VoltageLaw)
        self.mode = getattr(law, "command_mode", "torque")
        self.trajectory = trajectory
        n = trajectory.q_des.shape[1]
        self._shape = (n,)
        self._zero = np.zeros(n)
        self._zero.setflags(write=False)
        self._zero_command = np.zeros(getattr(law, "command_size", n))
        self._zero_command.setflags(write=False)
        self.steps_without_state = 0
        self.bad_states = 0

    def step(self, k: int, inputs: Mapping[str, InputSample]) -> dict[str, Any]:
        q_des, dq_des, ddq_des, ee_des = self.trajectory.sample(k)
        sample = inputs.get("state")
        state = None if sample is None else sample.value
        if state is None:
            self.steps_without_state += 1
            tau = self._zero
        elif getattr(state.q, "shape", None) != self._shape or getattr(
            state.dq, "shape", None
        ) != self._shape:
            self.bad_states += 1
            tau = self._zero
        else:
            u = self.law.compute(state.q, state.dq, q_des, dq_des, ddq_des)
            # The same array may go out twice (command and desired): nobody may edit it.
            u.setflags(write=False)
            if self.mode == "torque" and not hasattr(self.law, "last_torque"):
                return {
                    "command": JointCommand("torque", u),
                    "desired": JointState(q_des, dq_des, u, ee_des),
                }
            tau = self.law.last_torque
            tau.setflags(write=False)
            return {
                "command": JointCommand(self.mode, u),
                "desired": JointState(q_des, dq_des, tau, ee_des),
            }
        return {
            "command": JointCommand(self.mode, self._zero_command),
            "desired": JointState(q_des, dq_des, tau, ee_des),
        }

    def diagnostics(self) -> dict[str, float]:
        return {
            "steps_without_state": float(self.steps_without_state),
            "bad_states": float(self.bad_states),
        }
