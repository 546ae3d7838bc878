"""The robot: its single-source kinematic description, and (later) the MJCF builder and contact zones."""
from dsr.robot.description import DEFAULT_DESCRIPTION_PATH, ArmDescription, RobotDescription, load_description

__all__ = ["DEFAULT_DESCRIPTION_PATH", "ArmDescription", "RobotDescription", "load_description"]
