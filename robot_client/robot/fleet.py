"""Many robot agents in one OS process (`mob robot fleet`, issue 19).

A hundred interpreters do not fit two cores, so a market benchmark runs its robots as agents of
one process. Each agent is a `RobotDaemon` - the class `mob robot run` runs, on the same code
path - with its own key, state directory (journal, status, lock) and datasheet, in a thread of
its own. Per agent the guarantees stay those of a daemon: a kill -9 of the process is a kill -9
of every agent, and each resumes from its journal on the next start; a second daemon or fleet on
one of the state directories is refused. What is shared is only what an OS process shares: the
interpreter, one algod client per node the agents name - by default a `RoundCachedAlgod`,
which answers a read already made in the same round from memory, so a hundred agents polling
one Template cost the node about one agent's reads (`shared_reads: false` turns it off, for
comparison) - and one Zenoh session per set of endpoints the agents connect to (`MeshSessions`;
each agent keeps its own key, subscriptions, verifier and rate limits; `shared_mesh: false`
gives each its own session). Read counters go to `reads_file` every few seconds when named.

An agent that stops for good (an unhealable fault: disk full, corrupt journal) stops alone; its
exit code is reported with the others when the fleet ends. Failpoints that exit the process
(the fault tests' `crash-*`) would take every agent with them, so a fleet refuses them.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from mob.robot_client.robot.config import DaemonConfig

log = logging.getLogger(__name__)

MAX_AGENTS = 1000
STOP_TIMEOUT_S = 30.0
READS_EVERY_S = 5.0


class FleetConfig(BaseModel):
    """What `mob robot fleet --config FILE` reads: the agents, each a `mob robot run` config."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    robots: list[DaemonConfig] = Field(min_length=1, max_length=MAX_AGENTS)
    shared_reads: bool = Field(
        default=True,
        description="share reads of the same round between agents (one RoundCachedAlgod "
        "per node); false: one plain client per node, every agent's reads go to the node",
    )
    reads_file: Path | None = Field(
        default=None, description="JSON file the shared-read counters are written to"
    )
    shared_mesh: bool = Field(
        default=True,
        description="agents that connect to the same Zenoh endpoints share one session "
        "(each keeps its own key, subscriptions and limits); false: one session per agent",
    )

    @model_validator(mode="after")
    def _distinct(self) -> FleetConfig:
        for field in ("state_dir", "key_file"):
            seen: dict[Path, int] = {}
            for i, cfg in enumerate(self.robots):
                path = Path(getattr(cfg, field)).resolve()
                if path in seen:
                    raise ValueError(
                        f"robots[{i}].{field}: the same as robots[{seen[path]}]'s "
                        "(one state and one key per agent)"
                    )
                seen[path] = i
        for i, cfg in enumerate(self.robots):
            if cfg.fault != "none":
                raise ValueError(
                    f"robots[{i}].fault: {cfg.fault!r} exits the process, i.e. every agent; "
                    "run that robot as its own daemon"
                )
        return self


def _shared_client(cfg: DaemonConfig) -> Any:
    """The node a daemon with `cfg` would talk to, through a `RoundCachedAlgod`."""
    from mob.robot_client.chain.shared_reads import RoundCachedAlgod
    from mob.robot_client.robot.daemon import algod_for

    node = algod_for(cfg)
    return RoundCachedAlgod(node.algod_token, node.algod_address)


def agent_name(i: int, cfg: DaemonConfig) -> str:
    return f"{i:03d}-{cfg.datasheet}"


class Fleet:
    """The agents of one process: built (keys loaded, state locked) up front, then run."""

    def __init__(self, fleet: FleetConfig, algod: Any = None) -> None:
        from mob.robot_client.robot.daemon import RobotDaemon

        self.config = fleet
        self.stop_event = threading.Event()
        self.daemons: list[RobotDaemon] = []
        self.exit_codes: dict[str, int] = {}
        self.stuck: list[str] = []  # agents still running when `run` returned
        self.clients: dict[tuple[str | None, str | None], Any] = {}
        from mob.robot_client.mesh.transport import MeshSessions

        self.mesh_sessions = MeshSessions() if fleet.shared_mesh else None
        try:
            for cfg in fleet.robots:
                # one algod client per node the agents name (its calls are thread-safe)
                node = (cfg.algod_server, cfg.algod_token)
                if algod is None and fleet.shared_reads and node not in self.clients:
                    self.clients[node] = _shared_client(cfg)
                d = RobotDaemon(
                    cfg, algod=algod or self.clients.get(node), mesh_sessions=self.mesh_sessions
                )
                self.clients.setdefault(node, d.ctx.algod)
                self.daemons.append(d)
        except BaseException:
            for d in self.daemons:
                d.release()  # the state directories locked so far are free again
            if self.mesh_sessions is not None:
                self.mesh_sessions.close()
            raise

    def read_stats(self) -> dict[str, int]:
        """The shared clients' counters, summed: requests sent to a node, reads answered from
        the round cache, rounds seen (all 0 without shared reads)."""
        from mob.robot_client.chain.shared_reads import RoundCachedAlgod

        out = {"requests": 0, "hits": 0, "rounds": 0}
        for c in self.clients.values():
            if isinstance(c, RoundCachedAlgod):
                for k, v in c.stats.model_dump().items():
                    out[k] += v
        return out

    def _write_reads(self) -> None:
        if self.config.reads_file is None:
            return
        tmp = self.config.reads_file.with_suffix(".tmp")
        try:
            tmp.write_text(json.dumps(self.read_stats()))
            tmp.replace(self.config.reads_file)
        except OSError as exc:  # a counter file is not worth stopping robots for
            log.warning("reads_file: %s", exc)

    @property
    def names(self) -> list[str]:
        return [agent_name(i, d.cfg) for i, d in enumerate(self.daemons)]

    def stop(self) -> None:
        self.stop_event.set()
        for d in self.daemons:
            d.stop_event.set()

    def run(self) -> dict[str, int]:
        """Run every agent until `stop()` (or SIGTERM/SIGINT in the main thread); returns each
        agent's exit code (0, or the daemon's unhealable code, or 1 for a crash)."""
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, lambda *_: self.stop())
            signal.signal(signal.SIGINT, lambda *_: self.stop())
        threads = [
            threading.Thread(target=self._agent, args=(name, d), name=name, daemon=True)
            for name, d in zip(self.names, self.daemons, strict=True)
        ]
        for t in threads:
            t.start()
        log.info("fleet of %d agents running", len(threads))
        last_write = 0.0
        while any(t.is_alive() for t in threads) and not self.stop_event.is_set():
            self.stop_event.wait(0.5)
            if time.monotonic() - last_write >= READS_EVERY_S:
                self._write_reads()
                last_write = time.monotonic()
        self.stop()
        deadline = time.monotonic() + STOP_TIMEOUT_S  # for all agents, not each
        for t in threads:
            t.join(timeout=max(0.0, deadline - time.monotonic()))
        stuck = self.stuck = [t.name for t in threads if t.is_alive()]
        if stuck:  # e.g. a call to a node that went away: the process exits without them
            log.warning("%d agents did not stop in %.0f s: %s", len(stuck), STOP_TIMEOUT_S,
                        ", ".join(stuck[:10]))  # fmt: skip
        self._write_reads()
        if self.mesh_sessions is not None and not stuck:
            self.mesh_sessions.close()  # every agent has let go of it
        stats = self.read_stats()
        if stats["requests"]:
            log.info("shared reads: %(requests)d requests to the node, %(hits)d answered from "
                     "the round cache, %(rounds)d rounds", stats)  # fmt: skip
        return dict(self.exit_codes)

    def _agent(self, name: str, daemon: Any) -> None:
        from mob.robot_client.health.failure_policy import Unhealable
        from mob.robot_client.robot.daemon import exit_unhealable

        try:
            daemon.run()
            self.exit_codes[name] = 0
        except Unhealable as exc:
            self.exit_codes[name] = exit_unhealable(exc)
        except Exception:
            log.exception("agent %s crashed", name)
            self.exit_codes[name] = 1
