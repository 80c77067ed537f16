"""Robot bidder daemons: follow the market on chain and over Zenoh, bid, execute, deliver."""

from mob.robot_client.robot.config import DaemonConfig, parse_latlon
from mob.robot_client.robot.state import JobRecord, RobotStatusFile, read_status

__all__ = ["DaemonConfig", "JobRecord", "RobotStatusFile", "parse_latlon", "read_status"]
