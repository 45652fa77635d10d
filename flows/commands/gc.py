"""``scene3d gc``: remove the stage outputs that no kept run references."""

from __future__ import annotations

import typer

from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GiB"


@app.command("gc")
def gc_cmd(keep_runs: int = typer.Option(None, "--keep-runs", min=0,
                                         help="Keep the outputs of the N most recently started runs (default: every run)."),
           dry_run: bool = typer.Option(False, "--dry-run", help="Say what would be removed; remove nothing."),
           workspace: str = WorkspaceOpt) -> None:
    """Free the space of stage outputs that no kept run's manifest names (outputs are shared
    by runs: one is removed only when no kept run used it). A run still running keeps
    everything written since it started."""
    from storage import Workspace

    ws = Workspace(workspace_url(workspace), create=False)
    rep = ws.collect_garbage(keep_runs, dry_run=dry_run)
    verb = "would remove" if dry_run else "removed"
    runs = ", ".join(rep.kept_runs) if len(rep.kept_runs) <= 6 else \
        ", ".join(rep.kept_runs[:6]) + f" … ({len(rep.kept_runs)} runs)"
    typer.echo(f"kept {len(rep.kept_runs)} run(s): {runs or 'none'}")
    typer.echo(f"kept {rep.kept_outputs} stage outputs ({_size(rep.kept_bytes)}), "
               f"{rep.referenced} referenced by the kept runs")
    by_stage: dict[str, int] = {}
    for stage, _ in rep.removed:
        by_stage[stage] = by_stage.get(stage, 0) + 1
    detail = ", ".join(f"{s} {n}" for s, n in sorted(by_stage.items()))
    typer.echo(f"{verb} {len(rep.removed)} stage outputs, freeing {_size(rep.removed_bytes)}"
               + (f" ({detail})" if detail else ""))
