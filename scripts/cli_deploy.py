"""`mob deploy`: deploy a Template to the configured algod and record its app id."""

from __future__ import annotations

from pathlib import Path

import typer

from mob.scripts.common import JsonOpt, algo_amount, cli_errors, client_signer, emit


def register(app: typer.Typer) -> None:
    @app.command()
    def deploy(
        key: Path | None = typer.Option(
            None,
            "--key",
            dir_okay=False,
            help="File holding the creator's 25-word mnemonic (default: "
            "$MOB_KEY_FILE, or the embedded localnet's dispenser).",
        ),
        step_bps: int = typer.Option(100, help="Minimum bid decrement, basis points of best."),
        step_floor: float = typer.Option(0.001, help="Minimum bid decrement, Algo."),
        collateral_bps: int = typer.Option(2_000, help="Collateral ratio, basis points."),
        min_duration: int = typer.Option(10, help="Shortest bid/review window, s."),
        max_duration: int = typer.Option(30 * 86_400, help="Longest window, s."),
        commission_bps: int = typer.Option(500, help="Pioneer commission on resale, bps."),
        as_json: bool = JsonOpt,
    ) -> None:
        """Deploy a Template (ALGOD_SERVER/ALGOD_TOKEN, default the embedded localnet)."""
        from mob.contracts.clients.deploy import deploy as do_deploy
        from mob.contracts.clients.deploy import deployment_path
        from mob.contracts.clients.template_client import TemplateParams

        with cli_errors():
            params = TemplateParams(
                step_bps=step_bps,
                step_floor=algo_amount(step_floor, "--step-floor"),
                collateral_bps=collateral_bps,
                min_duration=min_duration,
                max_duration=max_duration,
                commission_bps=commission_bps,
            )
            client_signer(key)  # a bad --key fails here; the dispenser paying is said
            dep = do_deploy(key, params)
        out = dep.model_dump(mode="json")
        out["record"] = str(deployment_path())
        emit(out, as_json, title="Template deployed")
