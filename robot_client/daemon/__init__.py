"""Robot bidder daemons: follow the market on chain and over Zenoh, bid, execute, deliver."""

from robot_client.daemon.config import DaemonConfig, parse_latlon
from robot_client.daemon.state import JobRecord, RobotStatusFile, read_status

__all__ = ["DaemonConfig", "JobRecord", "RobotStatusFile", "parse_latlon", "read_status"]
