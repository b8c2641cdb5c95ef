"""Errors of the deploy tools (lab configuration, ROS 2 bridge)."""

__all__ = ["DeployError", "LabConfigError", "Ros2BridgeError", "Ros2DecodeError"]


class DeployError(Exception):
    """Base class of deploy errors."""


class LabConfigError(DeployError):
    """Bad ``insetnav lab-config`` input (robot ids, hosts, output folder)."""


class Ros2BridgeError(DeployError):
    """Bad ROS 2 bridge settings (namespace, distro, sensor limits, mounting offset)."""


class Ros2DecodeError(DeployError):
    """A CDR payload from ROS 2 that cannot be decoded or makes no sense; carries a reason."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
