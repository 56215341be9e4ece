# SPDX-License-Identifier: Apache-2.0
"""What the managed controller adds to rclpy's lifecycle node: a refusal that keeps it alive.

rclpy's ChangeState service looks a transition *label* up among the transitions of the current
state and answers ``success: false`` when it is not there, but hands a transition *id* to rcl
unchecked: an id the current state has no transition for (Nav2's lifecycle_manager and rclcpp
clients send ids) raises RCLError out of the executor and ends the process (rclpy 7.1.6, ROS 2
Jazzy; test_nodes_lifecycle.py sends one). :func:`refuse_unavailable_transitions` checks both
against rclpy's own state machine first and refuses with one WARN line.
"""

from __future__ import annotations

from typing import Any

from rclpy.lifecycle import LifecycleNodeMixin


def _lifecycle_internals(node: LifecycleNodeMixin) -> tuple[Any, Any]:
    """The node's ChangeState service and rcl state machine (rclpy has no public accessor).

    Checked against rclpy 7.1.6 (ROS 2 Jazzy): ``_service_change_state`` and
    ``_state_machine``, both set by LifecycleNodeMixin.__init__.
    """
    service = getattr(node, "_service_change_state", None)
    machine = getattr(node, "_state_machine", None)
    if service is None or machine is None or not callable(getattr(service, "callback", None)):
        raise RuntimeError("rclpy.lifecycle's LifecycleNodeMixin changed: this rclpy is newer "
                           "than 7.1 and mpc_tracker's lifecycle guard needs updating")
    return service, machine


def transition_name(machine: Any, transition_id: int, label: str) -> str:
    """A transition as a person reads it: its label, and its id when it was given by id."""
    if label:
        return f"'{label}'"
    labels = {item[0]: item[1] for item in machine.transition_graph}
    return f"'{labels.get(transition_id, 'unknown')}' (id {transition_id})"


def refuse_unavailable_transitions(node: LifecycleNodeMixin) -> None:
    """Answer a ChangeState request the current state has no transition for with failure.

    The label wins over the id, as in rclpy's own handler; an available one goes on to it.
    """
    service, machine = _lifecycle_internals(node)
    handle = service.callback

    def change_state(request: Any, response: Any) -> Any:
        transition = request.transition
        available = machine.available_transitions  # (id, label, start, ..., goal, ...)
        if any((item[1] == transition.label) if transition.label else item[0] == transition.id
               for item in available):
            return handle(request, response)
        state = machine.current_state[1]
        names = ", ".join(sorted({item[1] for item in available})) or "none"
        node.get_logger().warning(
            f"lifecycle transition {transition_name(machine, transition.id, transition.label)}"
            f" refused: not available in state '{state}' (available: {names}); still {state}")
        response.success = False
        return response

    service.callback = change_state
