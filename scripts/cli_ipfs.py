"""`mob ipfs ...`: the embedded IPFS node (thin layer over mob.robot_client.ipfs)."""

from __future__ import annotations

from pathlib import Path

import typer

from mob.scripts.common import JsonOpt, cli_errors, emit, fail

app = typer.Typer(
    help="Embedded IPFS node (js-ipfs serving the Kubo RPC API on loopback).",
    no_args_is_help=True,
)

DataDirOpt = typer.Option(
    None,
    "--data-dir",
    envvar="MOB_IPFS_DIR",
    file_okay=False,
    help="Node directory (default: ~/.local/share/mob/ipfs, or $MOB_HOME/ipfs).",
)
ApiOpt = typer.Option(
    None,
    "--ipfs-api",
    "--api",
    envvar="IPFS_API",
    help="Kubo RPC URL (default: the embedded node).",
)


@app.command()
def start(
    data_dir: Path | None = DataDirOpt,
    api_port: int = typer.Option(5001, "--api-port", help="RPC port on 127.0.0.1 (0: any free)."),
    swarm_port: int = typer.Option(
        4101, "--swarm-port", help="Swarm (libp2p TCP) port on 127.0.0.1 (0: any free)."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Start the node in the background (no-op if it already runs)."""
    from mob.robot_client.ipfs import node

    for name, port in (("--api-port", api_port), ("--swarm-port", swarm_port)):
        if not 0 <= port < 65536:
            fail(f"{name}: {port} is not a TCP port")
    with cli_errors():
        st = node.start(data_dir, api_port=api_port or None, swarm_port=swarm_port or None)
    emit(st, as_json, title="ipfs node started")


@app.command()
def stop(data_dir: Path | None = DataDirOpt, as_json: bool = JsonOpt) -> None:
    """Stop the node (its repo stays on disk)."""
    from mob.robot_client.ipfs import node

    with cli_errors():
        was = node.status(data_dir, probe=False).running
        st = node.stop(data_dir)
    emit({"stopped": was, "data_dir": st.data_dir}, as_json, title="ipfs node")


@app.command()
def status(data_dir: Path | None = DataDirOpt, as_json: bool = JsonOpt) -> None:
    """Whether the node runs, its RPC URL (`api`), peer id and swarm address."""
    from mob.robot_client.ipfs import node

    with cli_errors():
        st = node.status(data_dir)
    emit(st, as_json, title="ipfs node status")


@app.command()
def add(
    file: Path = typer.Argument(..., exists=True, dir_okay=False, help="File to add and pin."),
    api: str | None = ApiOpt,
    cid_version: int = typer.Option(1, "--cid-version", min=0, max=1),
    raw_leaves: bool = typer.Option(True, "--raw-leaves/--no-raw-leaves"),
    chunk_size: int = typer.Option(262_144, "--chunk-size", min=1, help="size-N chunker, bytes."),
    as_json: bool = JsonOpt,
) -> None:
    """Add a file through the RPC with explicit parameters; also shows the locally rebuilt CID."""
    from mob.robot_client.ipfs import AddParams, IpfsClient, compute_cid

    with cli_errors():
        params = AddParams(cid_version=cid_version, raw_leaves=raw_leaves, chunk_size=chunk_size)
        data = file.read_bytes()
        with IpfsClient(api) as c:
            res = c.add(data, params, name=file.name)
        local = compute_cid(data, params)
        out = {"cid": res.cid, "local_cid": local, "match": local == res.cid, "size": len(data)}
    emit(out, as_json, title=f"added {file.name}")
    if not out["match"]:
        raise typer.Exit(1)


@app.command()
def cid(
    file: Path = typer.Argument(..., exists=True, dir_okay=False),
    cid_version: int = typer.Option(1, "--cid-version", min=0, max=1),
    raw_leaves: bool = typer.Option(True, "--raw-leaves/--no-raw-leaves"),
    chunk_size: int = typer.Option(262_144, "--chunk-size", min=1),
    as_json: bool = JsonOpt,
) -> None:
    """Compute a file's CID locally (no node), as `ipfs add` with these parameters would."""
    from mob.robot_client.ipfs import AddParams, build_dag

    with cli_errors():
        params = AddParams(cid_version=cid_version, raw_leaves=raw_leaves, chunk_size=chunk_size)
        dag = build_dag(file.read_bytes(), params)
    emit({"cid": dag.cid, "blocks": len(dag.blocks), "params": params}, as_json, title="cid")


@app.command()
def cat(
    cid: str = typer.Argument(...),
    out: Path | None = typer.Option(
        None, "--out", "-o", dir_okay=False, help="Write here instead of stdout."
    ),
    api: str | None = ApiOpt,
    timeout: float = typer.Option(10.0, "--timeout", min=0.1, help="Bounded wait, seconds."),
    as_json: bool = typer.Option(
        False,
        "--json",
        help="Print {cid, size, out} (with --out) or {cid, size, base64} instead of the bytes.",
    ),
) -> None:
    """Fetch a file by CID (through the swarm if needed), bounded by --timeout."""
    import base64
    import sys

    from mob.robot_client.ipfs import IpfsClient

    with cli_errors(), IpfsClient(api) as c:
        data = c.cat(cid, timeout=timeout)
    if out:
        out.write_bytes(data)
    if as_json:
        body = {"out": str(out)} if out else {"base64": base64.b64encode(data).decode()}
        emit({"cid": cid, "size": len(data), **body}, True)
    elif not out:
        sys.stdout.buffer.write(data)


@app.command()
def connect(
    multiaddr: str = typer.Argument(..., help="/ip4/127.0.0.1/tcp/PORT/p2p/PEERID"),
    api: str | None = ApiOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Dial another node (swarm/connect) and list the peers."""
    from mob.robot_client.ipfs import IpfsClient

    with cli_errors(), IpfsClient(api) as c:
        res = c.swarm_connect(multiaddr)
        peers = c.swarm_peers()
    emit({"result": res, "peers": peers}, as_json, title="swarm")
