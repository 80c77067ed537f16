"""`mob cost`: price one task for one robot, printing every term of the cost model."""

from __future__ import annotations

import typer

from mob.scripts.common import JsonOpt, cli_errors, emit


def register(app: typer.Typer) -> None:
    """Attach the `cost` command to the main app."""

    @app.command("cost")
    def cost(
        datasheet: str = typer.Option(..., "--datasheet", help="Robot datasheet name."),
        task: str = typer.Option(..., "--task", help="map|image|process|relay."),
        distance_m: float = typer.Option(..., "--distance-m", help="D_task: distance to the task."),
        exec_distance_m: float = typer.Option(
            0.0, "--exec-distance-m", help="D_exec: distance driven during the task."
        ),
        t_task_s: float | None = typer.Option(
            None, "--t-task-s", help="Stationary time (default: from the datasheet)."
        ),
        model: str = typer.Option("v2", "--model", help="v1 (eq. 4.4) or v2 (eq. 4.5)."),
        lifetime_form: str = typer.Option(
            "plus-one", "--lifetime-form", help="LU = dt/L + 1 (plus-one) or dt/L (fraction)."
        ),
        fe: float | None = typer.Option(None, "--fe", help="Override F_E, $/Ws."),
        ft: float | None = typer.Option(None, "--ft", help="Override F_T, $/s."),
        margin: float = typer.Option(0.2, "--margin", help="Profit margin."),
        usd_per_algo: float = typer.Option(0.2, "--usd-per-algo", help="Exchange rate, $/Algo."),
        as_json: bool = JsonOpt,
    ) -> None:
        """Cost and price of one task for one robot, with every term of the cost function."""
        from mob.engine.cost_model import CostModel, CostParams, PricingPolicy
        from mob.engine.datasheet import get_datasheet
        from mob.engine.make_or_buy import check_capability
        from mob.engine.task import Task, TaskKind, TaskSpec

        with cli_errors():
            ds = get_datasheet(datasheet)
            params = CostParams.model_validate(
                {
                    "model": model,
                    "lifetime_form": lifetime_form,
                    "f_e": fe,
                    "f_t": ft,
                    "pricing": PricingPolicy(margin=margin, usd_per_algo=usd_per_algo),
                }
            )
            t = Task(
                task_id="cli", kind=TaskKind.parse(task), spec=TaskSpec(stationary_time_s=t_task_s)
            )
            b = CostModel(params).breakdown(ds, t, distance_m, exec_distance_m)
            decline = check_capability(ds, t)
            data = b.model_dump(mode="json")
            data["capable"] = decline is None
            data["decline_reason"] = None if decline is None else decline.value
            emit(data, as_json, title=f"cost of {t.kind.value} for {ds.name}")
