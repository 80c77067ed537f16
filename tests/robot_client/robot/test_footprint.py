"""A robot daemon imports only what a robot needs (issue 19: <= 100 MB per daemon process).

The daemon's own work - pricing a drive on the procedural DEM, building the map artefact,
talking to IPFS and algod - must not pull in the heavy libraries the simulation, the plots
and the benchmarks use; each of these cost a daemon 15-45 MB of RSS when it did. Run in a
fresh interpreter, since this test process has imported everything already.
"""

from __future__ import annotations

import json
import subprocess
import sys

# the libraries a daemon once carried, and what carried them
HEAVY = (
    "scipy",  # terrain bilinear / labels, goldberg's convex hull, craterstats' fits
    "matplotlib",  # craterstats' package __init__
    "craterstats",  # the production function, now read from its definitions file
    "httpx",  # the IPFS client, now on http.client
    "numba",  # the simulation's compiled kernels
    "ortools",
    "pandas",
)

WORK = """
import json, sys
import mob.scripts.cli  # `mob robot run` goes through the CLI
from mob.robot_client.robot.daemon import RobotDaemon
from mob.robot_client.robot.executor import Frame, build_artifact, simulate_drive
from mob.robot_client.ipfs.client import IpfsClient
from mob.engine.datasheet import table_4_7
from mob.engine.task import TaskKind
from mob.goldberg import MoonGrid

lander = (-43.3, -11.2)
cell = MoonGrid().cell(-43.29, -11.19, 12)
frame = Frame(lander)
drive = simulate_drive(table_4_7()[0], (0.0, 0.0), frame.task_waypoints(cell, TaskKind.MAP), 0)
art = build_artifact(cell, TaskKind.MAP, lander, 0, job_app_id=7, provider="p", survey_time="t")
IpfsClient("http://127.0.0.1:9").close()
print(json.dumps({"simulated": drive.simulated, "bytes": len(art.raster.data) + len(art.preview.data),
                  "modules": sorted({m.split(".")[0] for m in sys.modules})}))
"""


def test_a_daemons_work_imports_none_of_the_heavy_libraries() -> None:
    out = subprocess.run(
        [sys.executable, "-c", WORK], capture_output=True, text=True, timeout=120, check=True
    )
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["simulated"], "the drive ran on the DEM (not the straight-line fallback)"
    assert res["bytes"] > 1000
    loaded = sorted(set(HEAVY) & set(res["modules"]))
    assert loaded == [], f"a robot daemon's work imported {loaded}"
