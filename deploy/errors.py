"""Errors of the deploy tools (lab configuration, ROS 2 bridge, reports)."""

__all__ = ["DeployError", "LabConfigError", "ReportError", "Ros2BridgeError", "Ros2DecodeError"]


class DeployError(Exception):
    """Base class of deploy errors."""


class LabConfigError(DeployError):
    """Bad ``insetnav lab-config`` input (robot ids, hosts, output folder)."""


class ReportError(DeployError):
    """A run that cannot be reported: no recording, an unreadable file, no ground truth."""


class Ros2BridgeError(DeployError):
    """Bad ROS 2 bridge settings (namespace, distro, sensor limits, mounting offset)."""


class Ros2DecodeError(DeployError):
    """A CDR payload from ROS 2 that cannot be decoded or makes no sense; carries a reason."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
